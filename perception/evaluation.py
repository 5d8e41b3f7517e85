"""Accuracy of a perceived Scene against the Scene the simulated camera rendered.

Objects are matched through the ground-truth instance id each segment voted for. The
centroid error is the distance between the completed body's center (its pose position) and
the true object's center; nothing is measured against the visible points only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from casco_robot.geometry import quat_multiply, quat_to_matrix
from casco_robot.scene import Arrangement, Scene
from perception.scene_builder import SceneBuildResult

if TYPE_CHECKING:
    from perception.observer import MujocoWorld


@dataclass
class ObjectError:
    truth: str  # true object name
    label: str
    true_kind: str  # shape kind of the true object's first part
    kind: str  # how the body was reconstructed
    centroid_error: float  # m
    volume_ratio: float  # reconstructed / true volume
    label_correct: bool


@dataclass
class SceneError:
    n_true: int
    n_found: int
    duplicates: int  # segments matched to an already matched object (an object split in two)
    unmatched: int  # segments without a ground-truth instance
    support_height_error: float  # m, first support vs the true support height
    objects: list[ObjectError]

    @property
    def count_exact(self) -> bool:
        return self.n_found == self.n_true and self.duplicates == 0 and self.unmatched == 0


def evaluate(result: SceneBuildResult, truth: Scene, true_support_height: float = 0.0) -> SceneError:
    """Per-object errors of ``result`` against ``truth`` (the rendered scene)."""
    seen: set[int] = set()
    dup = unmatched = 0
    errs: list[ObjectError] = []
    for obj, seg, rec in zip(result.scene.objects, result.segments, result.objects):
        if seg.instance is None:
            unmatched += 1
            continue
        if seg.instance in seen:
            dup += 1
            continue
        seen.add(seg.instance)
        t = truth.objects[seg.instance]
        errs.append(
            ObjectError(
                t.name,
                obj.label,
                t.shapes[0].kind,
                rec.kind,
                float(np.linalg.norm(obj.pose.p - t.pose.p)),
                rec.volume / t.volume(),
                obj.label == t.label,
            )
        )
    h = result.segmentation.supports[0].height if result.segmentation.supports else np.nan
    return SceneError(len(truth.objects), len(result.scene.objects), dup, unmatched, abs(h - true_support_height), errs)


# ----------------------------------------------------------------------------- perceived vs true objects


def match_objects(perceived: Scene, true: Scene) -> np.ndarray:
    """For each perceived object, the index of the nearest true object (by position), -1 if none within 5 cm."""
    out = np.full(len(perceived.objects), -1, dtype=int)
    if not true.objects:
        return out
    tp = np.array([o.pose.position for o in true.objects])
    for i, o in enumerate(perceived.objects):
        d = np.linalg.norm(tp[:, :2] - np.asarray(o.pose.position)[:2], axis=1)
        j = int(np.argmin(d))
        if d[j] < 0.05:
            out[i] = j
    return out


def tracking_observer(perceived: Scene, true: Scene) -> Callable[[MujocoWorld, Any], Arrangement]:
    """Observation of the perceived objects from a simulated true world: each perceived object moves
    as the true object it stands for (its start pose composed with that object's motion)."""
    match = match_objects(perceived, true)
    x_p0 = perceived.arrangement()
    x_t0 = true.arrangement()
    conj = np.array([1.0, -1.0, -1.0, -1.0])

    def observe(world: MujocoWorld, data: Any) -> Arrangement:  # data: the world's mujoco.MjData
        xt = world.get_arrangement(data)
        pos = x_p0.positions.copy()
        quat = x_p0.quaternions.copy()
        for i, j in enumerate(match):
            if j < 0:
                continue
            dq = quat_multiply(
                xt.quaternions[j], x_t0.quaternions[j] * conj
            )  # the true object's rotation since the start
            pos[i] = xt.positions[j] + quat_to_matrix(dq) @ (x_p0.positions[i] - x_t0.positions[j])
            quat[i] = quat_multiply(dq, x_p0.quaternions[i])
        return Arrangement(pos, quat)

    return observe
