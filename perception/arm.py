"""The arm as the camera sees it: the Panda's collision links placed by forward kinematics.

The simulated camera renders these meshes (so a frame shows the arm where it is), and the tracker
drops every point within ``margin`` of their surfaces before it registers objects: on
the real robot the arm's own points would otherwise be taken for an object or pull an object's
ICP. The collision meshes enclose the links (convex, a few mm larger than the visual surface), so
the visible arm lies inside them; the margin covers calibration and joint-reading error.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import open3d as o3d

    from casco_robot.scene import Scene

ARM_RGBA = (0.9, 0.9, 0.92, 1.0)


def _tensor(a: np.ndarray) -> o3d.core.Tensor:
    """``a`` as an Open3D tensor (its own dtype, on the CPU)."""
    import open3d as o3d

    # open3d's stub makes dtype and device required; at runtime they default to a's dtype and the CPU
    return o3d.core.Tensor(a)  # type: ignore[call-overload]


@functools.lru_cache(maxsize=1)
def _link_meshes() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Vertices and faces of each collision geometry of the default robot, in its parent joint's frame."""
    import trimesh

    from casco_robot.robot import default_robot

    out = []
    for go in default_robot().geom_model.geometryObjects:
        path = getattr(go, "meshPath", "")
        g = go.geometry
        if hasattr(g, "halfSide"):  # the fingers are boxes
            m = trimesh.creation.box(extents=2.0 * np.asarray(g.halfSide))
        else:
            m = trimesh.load(path, force="mesh")
            m.apply_scale(np.asarray(go.meshScale))
        out.append((np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)))
    return tuple(out)


class ArmModel:
    """The arm's link meshes at a configuration, in the world (the robot base at ``base_T``)."""

    def __init__(self, base_T: np.ndarray | None = None, margin: float = 0.015) -> None:
        from casco_robot.robot import default_robot

        self.robot = default_robot()
        self.base_T = np.eye(4) if base_T is None else np.asarray(base_T, dtype=float)
        self.margin = float(margin)

    @classmethod
    def of_scene(cls, scene: Scene, margin: float = 0.015) -> ArmModel:
        return cls(scene.robot_base.matrix(), margin)

    def _placements(self, q: np.ndarray) -> list[np.ndarray]:
        """World pose (4x4) of every link's collision geometry at joints ``q``."""
        import pinocchio as pin

        r = self.robot
        pin.framesForwardKinematics(r.model, r.data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(r.model, r.data, r.geom_model, r.geom_data)
        return [self.base_T @ oMg.homogeneous for oMg in r.geom_data.oMg]

    def meshes(self, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(vertices, faces) of every link at joints ``q``, world frame."""
        return [(v @ T[:3, :3].T + T[:3, 3], f) for (v, f), T in zip(_link_meshes(), self._placements(q))]

    def mask(self, points: np.ndarray, q: np.ndarray) -> np.ndarray:
        """True for each point within ``margin`` of a link's surface: the camera sees the arm's
        surface, which lies inside the collision meshes by a few mm at most. Only points inside a
        link's own bounding box (in the link frame, grown by the margin) get a distance query."""
        import open3d as o3d

        near = np.zeros(len(points), dtype=bool)
        if len(points) == 0:
            return near
        placed = [(v, f, T, v @ T[:3, :3].T + T[:3, 3]) for (v, f), T in zip(_link_meshes(), self._placements(q))]
        # a full frame holds ~10^5 points: only those inside the whole arm's world box are tested per link
        lo = np.min([w.min(axis=0) for *_, w in placed], axis=0) - self.margin
        hi = np.max([w.max(axis=0) for *_, w in placed], axis=0) + self.margin
        sub = np.nonzero(np.all((points >= lo) & (points <= hi), axis=1))[0]
        cand = np.zeros(len(sub), dtype=bool)
        meshes = []
        for v, f, T, w in placed:
            local = (points[sub] - T[:3, 3]) @ T[:3, :3]
            inside = np.all((local >= v.min(axis=0) - self.margin) & (local <= v.max(axis=0) + self.margin), axis=1)
            if inside.any():
                cand |= inside
                meshes.append((w, f))
        idx = sub[cand]
        if len(idx) == 0:
            return near
        rc = o3d.t.geometry.RaycastingScene()
        for v, f in meshes:
            rc.add_triangles(_tensor(v.astype(np.float32)), _tensor(f.astype(np.uint32)))
        d = rc.compute_distance(_tensor(points[idx].astype(np.float32))).numpy()
        near[idx[d < self.margin]] = True
        return near
