"""The reality gap's belief (``casco-robot bench gap``, step 1 of :mod:`experiments.reality_gap`): the
generator's scene rendered by the simulated camera and built into a scene by perception, label-table
risks, the target chosen as the perceived object within ``TARGET_RADIUS`` of the true target's centre.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.scene import Scene

TARGET_RADIUS = 0.05  # m: the perceived target is the object whose centre is this close to the true one's
# The shelf family seen from the front: beside the robot, under the third board, looking at the second.
SHELF_CAMERA_EYE = (0.05, -0.38, 0.66)
SHELF_CAMERA_TARGET = (0.62, 0.0, 0.40)
SHELF_CROP = ((0.45, -0.395, 0.36), (0.765, 0.395, 0.73))  # the inside of the shelf above its second board


class PerceptionFailure(CascoError):
    """The belief of an instance could not be built (no support, no target, an error of perception)."""


@dataclass
class Belief:
    """The perceived scene (levels applied, goal at the perceived target), its risks, which true object
    each perceived one is (-1: none; the simulated camera's instance ids), and what perception made."""

    scene: Scene
    risks: np.ndarray
    truth_index: list[int]
    built: Any  # perception.scene_builder.SceneBuildResult
    segmentation: Any  # perception.segmentation.SegmentationOptions
    camera_pose: np.ndarray
    seconds: float


def camera_pose(family: str) -> np.ndarray:
    """T_base_camera of the family's simulated camera."""
    from perception.simcamera import SimulatedCamera, look_at

    if family == "shelf":
        return look_at(SHELF_CAMERA_EYE, SHELF_CAMERA_TARGET)
    return np.asarray(SimulatedCamera().T_base_camera)


def perceive(truth: Scene, family: str, seed: int) -> Belief:
    """The belief of ``truth`` (module docstring, step 1); PerceptionFailure when it cannot be built."""
    from casco_robot.scenarios import shelf_statics
    from casco_robot.scene import Goal
    from perception.scene_builder import SceneBuildOptions, build_scene
    from perception.segmentation import SegmentationOptions
    from perception.simcamera import SimulatedCamera
    from risk.estimators import LabelTableEstimator
    from risk.report import apply_report, risks_vector

    t0 = time.perf_counter()
    pose = camera_pose(family)
    seg = SegmentationOptions()
    opts = SceneBuildOptions(
        q_start=truth.q_start, robot_base=truth.robot_base, workspace=truth.workspace, progress=False
    )
    if family == "shelf":
        seg = replace(seg, crop_lower=SHELF_CROP[0], crop_upper=SHELF_CROP[1])
        opts = replace(opts, statics=shelf_statics())
    opts = replace(opts, segmentation=seg)
    try:
        frame = SimulatedCamera(T_base_camera=pose, seed=int(seed)).render(truth, arm_q=np.asarray(truth.q_start))
        built = build_scene([frame], opts)
    except CascoError as e:
        raise PerceptionFailure(f"{type(e).__name__}: {e}") from e
    scene = built.scene
    if not scene.objects:
        raise PerceptionFailure("perception found no objects")
    goal = truth.goal
    target = (
        truth.objects[truth.object_index(goal.target)]
        if goal is not None and goal.kind == "object" and goal.target is not None
        else None
    )
    if target is None:
        raise PerceptionFailure("the true scene has no object goal")
    p = np.asarray(target.pose.position, dtype=float)
    dist = [float(np.linalg.norm(np.asarray(o.pose.position) - p)) for o in scene.objects]
    k = int(np.argmin(dist))
    if dist[k] > TARGET_RADIUS:
        raise PerceptionFailure(
            f"the target {target.name} was not perceived (nearest perceived centre {dist[k] * 100:.1f} cm away)"
        )
    standoff = goal.standoff
    scene = replace(
        scene, goal=Goal.at_object(scene.objects[k].name, standoff=standoff), name=f"{truth.name}-perceived"
    )
    scene = apply_report(scene, LabelTableEstimator().assess(scene))
    truth_index = [int(s.instance) if s.instance is not None else -1 for s in built.segments]
    return Belief(scene, risks_vector(scene), truth_index, built, seg, pose, time.perf_counter() - t0)


def identity_belief(scene: Scene, family: str = "tabletop") -> Belief:
    """A belief that is ``scene`` itself (every object mapped to itself): for executing a plan in its own
    physics. It has no perception result, so it is for the open loop only."""
    from risk.report import risks_vector

    return Belief(scene, risks_vector(scene), list(range(len(scene.objects))), None, None, camera_pose(family), 0.0)
