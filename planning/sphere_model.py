"""The robot's sphere model, the geometry the static collision checker (:mod:`planning.collision`)
certifies edges with: batched forward kinematics of the Panda, spheres enclosing slabs of each link's
convex hull, the SRDF-enabled self-collision pairs, and the Lipschitz bounds on how far a joint step
moves a sphere. It depends only on the robot, so it is built once per robot (reading the meshes is
slow); the reasoning that makes it sound is in :mod:`planning.collision`'s docstring.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.robot import Robot


class CollisionModelError(CascoError):
    """The robot or a static obstacle cannot be turned into the collision model."""


class BatchKinematics:
    """Numpy forward kinematics of the Panda's seven revolute-z joints for many configurations at once."""

    def __init__(self, robot: Robot) -> None:
        m = robot.model
        for i in range(1, 8):
            if m.joints[i].shortname() != "JointModelRZ":
                raise CollisionModelError(
                    f"joint {m.names[i]} is {m.joints[i].shortname()}, batch FK expects revolute-z joints"
                )
            if m.parents[i] != i - 1:
                raise CollisionModelError(f"joint {m.names[i]} does not follow joint {i - 1}: not a serial chain")
        self.R0 = np.stack([m.jointPlacements[i].rotation for i in range(1, 8)])  # (7,3,3) placement in parent joint
        self.p0 = np.stack([m.jointPlacements[i].translation for i in range(1, 8)])
        tcp = m.frames[robot.tcp_id]
        if tcp.parentJoint != 7:
            raise CollisionModelError("TCP frame is not attached to joint 7")
        self.tcp = tcp.placement.homogeneous.copy()

    def joint_frames(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (B,8,3,3) and origins (B,8,3) of frames 0 (base) .. 7 in the base frame."""
        Q = np.atleast_2d(Q)
        B = Q.shape[0]
        R = np.empty((B, 8, 3, 3))
        p = np.empty((B, 8, 3))
        R[:, 0], p[:, 0] = np.eye(3), 0.0
        c, sn = np.cos(Q), np.sin(Q)
        for i in range(7):
            Rp = R[:, i]
            p[:, i + 1] = p[:, i] + (Rp.reshape(-1, 3) @ self.p0[i]).reshape(B, 3)
            M = (Rp.reshape(-1, 3) @ self.R0[i]).reshape(B, 3, 3)  # one GEMM for the whole batch
            ci, si = c[:, i, None], sn[:, i, None]
            R[:, i + 1, :, 0] = M[:, :, 0] * ci + M[:, :, 1] * si  # times Rz(q_i): mixes columns 0 and 1
            R[:, i + 1, :, 1] = M[:, :, 1] * ci - M[:, :, 0] * si
            R[:, i + 1, :, 2] = M[:, :, 2]
        return R, p

    def tcp_poses(self, Q: np.ndarray) -> np.ndarray:
        """TCP poses (B,4,4) in the base frame."""
        R, p = self.joint_frames(Q)
        T = np.zeros((len(R), 4, 4))
        T[:, :3, :3] = R[:, 7] @ self.tcp[:3, :3]
        T[:, :3, 3] = p[:, 7] + R[:, 7] @ self.tcp[:3, 3]
        T[:, 3, 3] = 1.0
        return T


@dataclass
class SphereModel:
    """Spheres enclosing the robot: centre in its joint frame, radius, joint index (0 = base) and link name."""

    centers: np.ndarray  # (S,3)
    radii: np.ndarray  # (S,)
    joint: np.ndarray  # (S,) int
    link: list[str] = field(default_factory=list)
    self_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))  # (P,2) sphere index pairs


def _geometry_vertices(geom: Any) -> np.ndarray:
    """Vertices of one pinocchio collision geometry (a ``GeometryObject``) in its parent joint's frame."""
    import trimesh

    g = geom.geometry
    kind = type(g).__name__
    if kind == "Box":
        h = np.asarray(g.halfSide)
        pts = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    elif geom.meshPath and geom.meshPath.lower().endswith((".stl", ".obj", ".dae", ".ply")):
        mesh = trimesh.load(geom.meshPath, force="mesh")
        if not isinstance(mesh, trimesh.Trimesh):
            raise CollisionModelError(f"robot collision mesh {geom.meshPath} did not load as one mesh")
        pts = np.asarray(mesh.vertices) * np.asarray(geom.meshScale)
    else:
        raise CollisionModelError(f"robot collision geometry {geom.name} has unsupported type {kind}")
    T = geom.placement.homogeneous
    return pts @ T[:3, :3].T + T[:3, 3]


def _enclosing_spheres(points: np.ndarray, slab_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres whose union contains the convex hull of ``points``: one per slab along the longest axis."""
    import trimesh

    hull = trimesh.convex.convex_hull(points)
    to_obb, extents = trimesh.bounds.oriented_bounds(hull)
    order = np.argsort(extents)[::-1]
    axis_len = extents[order[0]]
    cross = 0.5 * (extents[order[1]] + extents[order[2]])
    n = max(1, int(np.ceil(axis_len / max(slab_ratio * cross, 1e-3))))
    from_obb = np.linalg.inv(to_obb)
    axis_w = from_obb[:3, :3][:, order[0]]  # longest axis in the joint frame
    t = hull.vertices @ axis_w
    edges = np.linspace(t.min(), t.max(), n + 1)
    # vertices of hull ∩ slab = hull vertices inside the slab + crossings of hull edges with the slab planes
    ev = hull.vertices[hull.edges_unique]  # (n_edges, 2, 3)
    et = t[hull.edges_unique]
    crossings = []
    for plane in edges[1:-1]:
        crossing = (et[:, 0] - plane) * (et[:, 1] - plane) < 0
        a, b, ta, tb = ev[crossing, 0], ev[crossing, 1], et[crossing, 0], et[crossing, 1]
        crossings.append(a + ((plane - ta) / (tb - ta))[:, None] * (b - a))
    cuts = np.concatenate(crossings) if crossings else np.zeros((0, 3))
    tc = cuts @ axis_w
    centers, radii = [], []
    tol = 1e-9 + 1e-9 * abs(axis_len)
    for k in range(n):
        v = np.vstack(
            [
                hull.vertices[(t >= edges[k] - tol) & (t <= edges[k + 1] + tol)],
                cuts[(tc >= edges[k] - 1e-7) & (tc <= edges[k + 1] + 1e-7)],
            ]
        )
        if len(v) == 0:
            continue
        lo, hi = v.min(0), v.max(0)
        c = 0.5 * (lo + hi)
        centers.append(c)
        radii.append(float(np.linalg.norm(v - c, axis=1).max()) + 1e-5)
    return np.array(centers), np.array(radii)


def build_sphere_model(robot: Robot, slab_ratio: float = 0.6) -> SphereModel:
    """Spheres enclosing every collision geometry of ``robot`` and the SRDF-enabled self-collision sphere pairs."""
    gm = robot.geom_model
    # one convex hull per link (union of its geometries: fewer, slightly larger spheres, fewer pairs)
    link_of = [geom.name.rsplit("_", 1)[0] for geom in gm.geometryObjects]
    link_names = list(dict.fromkeys(link_of))
    centers: list[np.ndarray] = []
    radii: list[np.ndarray] = []
    joints: list[int] = []
    links: list[str] = []
    link_index: list[int] = []
    for li, name in enumerate(link_names):
        members = [g for g, ln in zip(gm.geometryObjects, link_of) if ln == name]
        pts = np.concatenate([_geometry_vertices(g) for g in members])
        c, r = _enclosing_spheres(pts, slab_ratio)
        centers.append(c)
        radii.append(r)
        joints += [members[0].parentJoint] * len(r)
        links += [name] * len(r)
        link_index += [li] * len(r)
    sphere_link = np.array(link_index)
    link_pairs = {
        tuple(sorted((link_names.index(link_of[cp.first]), link_names.index(link_of[cp.second]))))
        for cp in gm.collisionPairs
    }
    pairs = []
    for la, lb in sorted(link_pairs):
        a, b = np.flatnonzero(sphere_link == la), np.flatnonzero(sphere_link == lb)
        pairs.append(np.stack(np.meshgrid(a, b, indexing="ij"), -1).reshape(-1, 2))
    sp = np.concatenate(pairs) if pairs else np.zeros((0, 2), int)
    order = np.argsort(np.array(joints), kind="stable")  # spheres grouped by joint for the batched transform
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    C, Rr, J = np.concatenate(centers)[order], np.concatenate(radii)[order], np.array(joints)[order]
    return SphereModel(C, Rr, J, [links[i] for i in order], inv[sp])


_SPHERE_MODELS: weakref.WeakKeyDictionary[Robot, dict[float, SphereModel]] = weakref.WeakKeyDictionary()


def _cached_sphere_model(robot: Robot, slab_ratio: float) -> SphereModel:
    """The sphere model depends only on the robot: build it once per robot (reading its meshes is slow;
    see docs/measurements.md#the-robots-sphere-model)."""
    models = _SPHERE_MODELS.setdefault(robot, {})
    if slab_ratio not in models:
        models[slab_ratio] = build_sphere_model(robot, slab_ratio)
    return models[slab_ratio]


def _link_pair_table(
    s: SphereModel,
) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per link: sphere slice, joint, bounding-sphere centre and radius; the enabled link pairs (first, second link index)."""
    names = list(dict.fromkeys(s.link))
    slices, joint, center, radius = [], [], [], []
    for name in names:
        idx = np.flatnonzero(np.array(s.link) == name)
        a0, a1 = int(idx.min()), int(idx.max()) + 1
        if a1 - a0 != len(idx):
            raise CollisionModelError(f"spheres of link {name} are not contiguous")
        c = 0.5 * (s.centers[a0:a1].min(0) + s.centers[a0:a1].max(0))
        slices.append((a0, a1))
        joint.append(int(s.joint[a0]))
        center.append(c)
        radius.append(float((np.linalg.norm(s.centers[a0:a1] - c, axis=1) + s.radii[a0:a1]).max()))
    pairs = sorted({tuple(sorted((names.index(s.link[i]), names.index(s.link[j])))) for i, j in s.self_pairs})
    pa = np.array([p[0] for p in pairs], int)
    pb = np.array([p[1] for p in pairs], int)
    return slices, np.array(joint), np.array(center), np.array(radius), pa, pb


def lipschitz_radii(robot: Robot, spheres: SphereModel) -> np.ndarray:
    """R_i (7,): bound, over all configurations, on the distance from joint i's axis to any robot point beyond it.

    Includes the sphere radii, so M(dq) = sum |dq_i| R_i bounds the motion of every point of every sphere.
    """
    m = robot.model
    link_len = np.array([np.linalg.norm(m.jointPlacements[i].translation) for i in range(1, 8)])  # |o_i - o_{i-1}|
    R = np.zeros(7)
    for c, r, j in zip(spheres.centers, spheres.radii, spheres.joint):
        for i in range(1, j + 1):  # joint i (1-based) moves spheres on joints >= i
            chain = link_len[i:j].sum()  # from origin of joint i to origin of joint j
            R[i - 1] = max(R[i - 1], chain + np.linalg.norm(c) + r)
    return R


def sphere_lipschitz(robot: Robot, spheres: SphereModel) -> np.ndarray:
    """(7,S): R[i, s] bounds, over all configurations, the distance from joint i+1's axis to sphere s's centre (0 if not moved)."""
    m = robot.model
    link_len = np.array([np.linalg.norm(m.jointPlacements[i].translation) for i in range(1, 8)])
    R = np.zeros((7, len(spheres.radii)))
    for s, (c, j) in enumerate(zip(spheres.centers, spheres.joint)):
        for i in range(1, j + 1):
            R[i - 1, s] = link_len[i:j].sum() + np.linalg.norm(c)
    return R
