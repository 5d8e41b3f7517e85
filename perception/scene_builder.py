"""Frames -> Scene: segmentation, per-segment completion and decomposition, statics, object crops.

The Scene's statics are slabs under the detected support planes (the visible extent of each
plane, ``support_thickness`` thick), or a configured static layout when one is given (a
known table or shelf model is better than its visible part).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from casco_robot.geometry import matrix_to_quat
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape, StaticObstacle, Workspace
from perception.frames import Frame
from perception.reconstruction import (
    ReconstructedObject,
    ReconstructionError,
    ReconstructionOptions,
    plane_frame,
    reconstruct_segment,
)
from perception.segmentation import Segmentation, SkippedCluster, segment_frames
from perception.segments import Segment, SegmentationOptions, SupportPlane


@dataclass
class SceneBuildOptions:
    """How a Scene is assembled from frames.

    ``statics``: a configured static layout replacing the detected supports (None = detect).
    ``q_start`` None = the robot's home configuration; ``goal`` None = stay at ``q_start``.
    ``workspace`` None = the segmentation crop box.
    """

    segmentation: SegmentationOptions = field(default_factory=SegmentationOptions)
    reconstruction: ReconstructionOptions = field(default_factory=ReconstructionOptions)
    statics: list[StaticObstacle] | None = None
    support_thickness: float = 0.025  # m
    support_rgba: tuple[float, float, float, float] = (0.55, 0.45, 0.35, 1.0)
    crop_padding: int = 4  # px around a segment's bounding box
    name: str = "perceived"
    q_start: tuple[float, ...] | None = None
    goal: Goal | None = None
    robot_base: Pose = field(default_factory=Pose)
    workspace: Workspace | None = None
    progress: bool = True  # tqdm bar over the decomposition of segments
    # The arm at q_start (at robot_base; a frame that carries its joints: at those) may be in view: points
    # within this distance of its collision links are dropped before segmentation, so the arm never becomes
    # an object. None: nothing masked.
    arm_margin: float | None = 0.015  # m


@dataclass
class SceneBuildResult:
    """The Scene plus what produced it: ``objects[i]`` and ``segments[i]`` belong to ``scene.objects[i]``."""

    scene: Scene
    segmentation: Segmentation
    objects: list[ReconstructedObject]
    segments: list[Segment]
    timings: dict[str, float]


def support_static(support: SupportPlane, name: str, thickness: float, rgba: Sequence[float]) -> StaticObstacle:
    """A box slab whose top face is the support plane's visible extent (minimum-area rectangle)."""
    import cv2

    c = support.inliers.mean(axis=0)
    T0 = plane_frame(support, c[:2])
    uv = ((support.inliers - T0[:3, 3]) @ T0[:3, :3])[:, :2]
    (cx, cy), (w, h), ang = cv2.minAreaRect(uv.astype(np.float32))
    yaw = np.radians(ang)
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    R = T0[:3, :3] @ Rz
    pos = T0[:3, 3] + T0[:3, :3] @ np.array([cx, cy, 0.0]) - R[:, 2] * thickness / 2
    return StaticObstacle(
        name, [Shape.box((w / 2, h / 2, thickness / 2))], Pose.of(pos, matrix_to_quat(R)), rgba=_rgba(rgba)
    )


def color_crop(
    frames: list[Frame], seg: Segment, cloud_frame: np.ndarray, cloud_pixel: np.ndarray, padding: int
) -> np.ndarray:
    """Color crop of the segment's pixel bounding box in the frame that sees most of it."""
    fi = cloud_frame[seg.point_index]
    k = int(np.bincount(fi).argmax())
    f = frames[k]
    v, u = np.divmod(cloud_pixel[seg.point_index][fi == k], f.intrinsics.width)
    r0, r1 = max(0, v.min() - padding), min(f.intrinsics.height, v.max() + 1 + padding)
    c0, c1 = max(0, u.min() - padding), min(f.intrinsics.width, u.max() + 1 + padding)
    return f.color[r0:r1, c0:c1].copy()


def _object_name(label: str, i: int, taken: set[str]) -> str:
    base = "".join(ch if ch.isalnum() else "_" for ch in label.strip().lower()) or "object"
    name = f"{base}_{i}"
    while name in taken:
        name += "_"
    taken.add(name)
    return name


def _rgba(v: Sequence[float]) -> tuple[float, float, float, float]:
    r, g, b, a = v
    return (r, g, b, a)


def _xyz(v: Sequence[float]) -> tuple[float, float, float]:
    x, y, z = v
    return (x, y, z)


def _start_joints(q_start: Sequence[float] | None) -> tuple[float, ...]:
    if q_start is None:
        from casco_robot.robot import Q_HOME

        return tuple(float(v) for v in Q_HOME)
    return tuple(float(v) for v in q_start)


def build_scene(frames: Frame | list[Frame], options: SceneBuildOptions | None = None) -> SceneBuildResult:
    """A MuJoCo-ready Scene from one or more calibrated RGB-D frames of the same moment.

    Raises FrameError (no depth), SupportPlaneError (no table/shelf found). Clusters that
    cannot be reconstructed reliably are skipped and listed in ``result.segmentation.skipped``.
    """
    from tqdm import tqdm

    opts = options or SceneBuildOptions()
    frames = [frames] if isinstance(frames, Frame) else list(frames)
    t0 = time.perf_counter()
    q_start = _start_joints(opts.q_start)
    exclude = None
    if opts.arm_margin is not None:
        from perception.arm import ArmModel

        arm = ArmModel(opts.robot_base.matrix(), opts.arm_margin)

        # each frame's arm where it was when the frame was taken (a wrist camera's frames: at their joints)
        frame_q = [np.asarray(q_start) if f.joints is None else f.joints for f in frames]

        def exclude(points: np.ndarray, frame_index: np.ndarray) -> np.ndarray:
            out = np.zeros(len(points), dtype=bool)
            groups: dict[bytes, list[int]] = {}
            for k, q in enumerate(frame_q):
                groups.setdefault(np.asarray(q, dtype=float).tobytes(), []).append(k)
            for ks in groups.values():
                sel = np.isin(frame_index, ks)
                if sel.any():
                    out[sel] = arm.mask(points[sel], frame_q[ks[0]])
            return out

    seg = segment_frames(frames, opts.segmentation, exclude=exclude)
    t1 = time.perf_counter()

    objects: list[MovableObject] = []
    recon: list[ReconstructedObject] = []
    taken: set[str] = set()
    kept: list[Segment] = []
    for s in tqdm(seg.segments, desc="decomposition", unit="object", disable=not opts.progress, leave=False):
        try:
            r = reconstruct_segment(s, seg.supports[s.support], options=opts.reconstruction)
        except ReconstructionError as e:
            centroid = _xyz([float(v) for v in s.points.mean(axis=0)])
            seg.skipped.append(SkippedCluster(len(s.point_index), centroid, f"not reconstructed: {e}"))
            continue
        kept.append(s)
        r_, g_, b_ = (float(c) for c in seg.cloud.colors[s.point_index].mean(axis=0) / 255.0)
        rgba = (r_, g_, b_, 1.0)
        objects.append(
            MovableObject(
                name=_object_name(s.label, len(objects), taken),
                label=s.label,
                shapes=r.shapes,
                pose=r.pose,
                mass=r.mass,
                rgba=rgba,
                crop=color_crop(frames, s, seg.cloud.frame_index, seg.cloud.pixel, opts.crop_padding),
            )
        )
        recon.append(r)
    t2 = time.perf_counter()

    if opts.statics is not None:
        statics = list(opts.statics)
    else:
        statics = [
            support_static(sp, f"support_{k}", opts.support_thickness, opts.support_rgba)
            for k, sp in enumerate(seg.supports)
        ]
    ws = opts.workspace or Workspace(_xyz(opts.segmentation.crop_lower), _xyz(opts.segmentation.crop_upper))
    scene = Scene(
        name=opts.name,
        statics=statics,
        objects=objects,
        q_start=q_start,
        goal=opts.goal or Goal.joints(q_start),
        robot_base=opts.robot_base,
        workspace=ws,
        metadata={
            "source": "perception",
            "frames": len(frames),
            "timestamps": [f.timestamp for f in frames],
            "support_heights": [sp.height for sp in seg.supports],
            "skipped_clusters": [
                {"n_points": k.n_points, "centroid": list(k.centroid), "reason": k.reason}
                for k in seg.skipped
                if k.n_points >= opts.segmentation.min_cluster_voxels
            ],
            "reconstruction": [r.kind for r in recon],
        },
    )
    return SceneBuildResult(
        scene, seg, recon, kept, {"segmentation": t1 - t0, "reconstruction": t2 - t1, "total": t2 - t0}
    )
