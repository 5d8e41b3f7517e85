"""The robot's swept geometry along a roadmap edge, from the world model's own collision geometry.

Two questions are answered here without physics:

- *Contact-free shortcut* (outer geometry): does the sweep stay farther than a margin from
  every object at an arrangement X? Checked with MuJoCo's own ``mj_geomDistance`` on the very
  geoms the rollout collides (robot convex hulls vs object parts), at configurations spaced so
  that no robot point moves more than ``resolution`` between two checks.
- *Certain displacement* (inner geometry): which objects does the sweep overlap so deeply that
  an object still within tolerance of its episode-start pose must leave that tolerance? Checked
  with balls inscribed in the robot's link hulls against exact signed distances of the objects'
  convex parts, eroded by every slack that could let the robot slip past (pose tolerance,
  contact penetration, the largest robot deviation that is not a "blocked" failure).

Both rely on one bound: a joint-space deviation e moves every robot point by at most
``sum_i R_i |e_i|`` (``deviation_weights``), where R_i bounds the distance of any robot point
distal to joint i from that joint's axis over all configurations.
"""

from __future__ import annotations

from collections.abc import Container, Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from casco_robot.scene import Arrangement, MovableObject, Shape

if TYPE_CHECKING:
    from casco_robot.world import World


def _rotate(quats: np.ndarray, vecs: np.ndarray) -> np.ndarray:
    """Rotate ``vecs`` (..., 3) by unit quaternions (..., 4) (w, x, y, z); broadcasts."""
    w = quats[..., :1]
    u = quats[..., 1:]
    t = 2.0 * np.cross(u, vecs)
    return vecs + w * t + np.cross(u, t)


def _rotate_inv(quats: np.ndarray, vecs: np.ndarray) -> np.ndarray:
    conj = quats * np.array([1.0, -1.0, -1.0, -1.0])
    return _rotate(conj, vecs)


def shape_signed_distance_upper(shape: Shape, pts: np.ndarray) -> np.ndarray:
    """An upper bound on the signed distance (negative inside) from ``pts`` (n, 3, in the shape's
    body frame) to the convex part ``shape``; exact for boxes, cylinders and spheres, and for mesh
    parts exact inside (the part is convex) and the nearest-vertex distance outside."""
    T = shape.pose.matrix()
    y = (pts - T[:3, 3]) @ T[:3, :3]  # into the part frame
    if shape.kind == "box":
        q = np.abs(y) - np.asarray(shape.size)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    if shape.kind == "cylinder":
        r, h = shape.size
        q = np.stack([np.hypot(y[:, 0], y[:, 1]) - r, np.abs(y[:, 2]) - h], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    if shape.kind == "sphere":
        return np.linalg.norm(y, axis=1) - shape.size[0]
    from scipy.spatial import ConvexHull

    v = np.asarray(shape.vertices, dtype=float)
    eq = ConvexHull(v).equations  # n.x + d <= 0 inside, |n| = 1
    plane = y @ eq[:, :3].T + eq[:, 3]
    inside = plane.max(axis=1)
    nearest_vertex = np.sqrt(((y[:, None, :] - v[None]) ** 2).sum(-1)).min(axis=1)
    return np.where(inside <= 0.0, inside, nearest_vertex)


def _hull_equations(points: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    return ConvexHull(points).equations


def _inscribed_balls(verts: np.ndarray, n_axis: int = 9, min_radius: float = 0.004) -> list[tuple[np.ndarray, float]]:
    """Balls inside the convex hull of ``verts``: centres along the hull's principal axis (and the
    centroid), each with the largest radius that keeps it inside every hull facet."""
    eq = _hull_equations(verts)
    c = verts.mean(axis=0)
    _, _, vt = np.linalg.svd(verts - c, full_matrices=False)
    axis = vt[0]
    proj = (verts - c) @ axis
    ts = np.linspace(proj.min(), proj.max(), n_axis + 2)[1:-1]
    balls = []
    for t in np.concatenate([[0.0], ts]):
        p = c + t * axis
        r = float(-(eq[:, :3] @ p + eq[:, 3]).max())
        if r >= min_radius:
            balls.append((p, r))
    return balls


def geom_local_points(model: Any, g: int) -> np.ndarray:
    """Points whose convex hull is MuJoCo's collision shape of geom ``g``, in the geom frame."""
    import mujoco

    t = model.geom_type[g]
    s = model.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        return np.asarray(model.mesh_vert[a : a + n], dtype=float)
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return np.array([[sx * s[0], sy * s[1], sz * s[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    raise ValueError(f"robot geom {g} has unsupported type {int(t)} for the sweep model (mesh or box expected)")


class RobotSweep:
    """Robot geometry of a World along straight joint-space edges.

    ``deviation_weights`` (7,): R_i, so that a joint deviation e moves any robot point by at most
    ``R @ |e|``. ``robot_geoms``: the robot's MuJoCo geom ids. Inner balls (for certain
    displacement) are inscribed in the same convex hulls MuJoCo collides.
    """

    def __init__(self, world: World) -> None:
        import mujoco

        self._mujoco = mujoco
        self.world = world
        m = world.model
        self.model = m
        self.data = mujoco.MjData(m)
        self.robot_geoms = np.nonzero(world.geom_is_robot)[0]
        self.object_geoms = np.nonzero(world.geom_object >= 0)[0]
        self.object_geom_owner = world.geom_object[self.object_geoms]
        self.deviation_weights = self._deviation_weights()
        local = [geom_local_points(m, int(g)) for g in self.robot_geoms]
        self._vert_geom = np.concatenate([np.full(len(p), g) for g, p in zip(self.robot_geoms, local)])
        self._vert_local = np.concatenate(local)
        # inner balls: (geom index into robot_geoms, centre in geom frame, radius)
        owner, centres, radii = [], [], []
        for k, g in enumerate(self.robot_geoms):
            for c, r in _inscribed_balls(geom_local_points(m, int(g))):
                owner.append(k)
                centres.append(c)
                radii.append(r)
        self.ball_geom = np.array(owner, dtype=int)
        self.ball_centre = np.array(centres, dtype=float).reshape(-1, 3)
        self.ball_radius = np.array(radii, dtype=float)
        # balls are grouped by geom: those of robot geom k are ball_ptr[k]:ball_ptr[k + 1]
        self._ball_ptr = np.searchsorted(self.ball_geom, np.arange(len(self.robot_geoms) + 1))

    def max_point_deviation(self, q_a: np.ndarray, q_b: np.ndarray) -> float:
        """Exact largest distance between the positions of any robot point at q_a and at q_b (a rigid
        motion moves a convex hull's points farthest at its vertices, so the hull vertices suffice)."""
        mujoco = self._mujoco
        m, d = self.model, self.data
        g = self._vert_geom
        out = []
        for q in (q_a, q_b):
            d.qpos[self.world.arm_qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            out.append(d.geom_xpos[g] + np.einsum("nij,nj->ni", d.geom_xmat[g].reshape(-1, 3, 3), self._vert_local))
        return float(np.sqrt(((out[0] - out[1]) ** 2).sum(axis=1).max()))

    def penetration(self, qpos: np.ndarray, obj: int) -> float:
        """Geometric penetration depth (>= 0) of the robot into object ``obj`` at the full state ``qpos``
        (MuJoCo's signed distance of the convex shapes; the contact list's reported depth can jump along a
        non-minimal normal for a step or two, e.g. a finger box sliding over a lying can)."""
        mujoco = self._mujoco
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        depth = 0.0
        for og in self.object_geoms[self.object_geom_owner == obj]:
            for g in self.robot_geoms:
                dist = mujoco.mj_geomDistance(m, d, int(g), int(og), 0.0, None)
                depth = max(depth, -dist)
        return depth

    def _deviation_weights(self) -> np.ndarray:
        """R_i from joint-anchor chain lengths plus each link's farthest hull point from its own joint
        (both are configuration independent: anchors and hulls are fixed in their link frames)."""
        mujoco = self._mujoco
        m, d, w = self.model, self.data, self.world
        d.qpos[:] = m.qpos0
        mujoco.mj_kinematics(m, d)
        arm_joints = [m.jnt_qposadr.tolist().index(a) for a in w.arm_qpos_adr]
        anchors = np.array([d.xanchor[j] for j in arm_joints])
        joint_body = [int(m.jnt_bodyid[j]) for j in arm_joints]

        def owning_joint(body: int) -> int:  # index 0..6 of the nearest arm joint at or above body, -1 = base
            while body > 0:
                if body in joint_body:
                    return joint_body.index(body)
                body = int(m.body_parentid[body])
            return -1

        reach = np.zeros(7)  # farthest hull point of link k (joint k's rigid group) from anchor k
        for g in self.robot_geoms:
            k = owning_joint(int(m.geom_bodyid[g]))
            if k < 0:
                continue
            pts = d.geom_xpos[g] + geom_local_points(m, int(g)) @ d.geom_xmat[g].reshape(3, 3).T
            reach[k] = max(reach[k], float(np.linalg.norm(pts - anchors[k], axis=1).max()))
        link = np.linalg.norm(np.diff(anchors, axis=0), axis=1)  # |a_{k+1} - a_k|
        R = np.zeros(7)
        for i in range(7):
            chain = 0.0
            best = 0.0
            for k in range(i, 7):
                best = max(best, chain + reach[k])
                if k < 6:
                    chain += link[k]
            R[i] = best
        return R

    # ------------------------------------------------------------------ sampling

    def samples(self, q_u: np.ndarray, q_v: np.ndarray, resolution: float) -> np.ndarray:
        """Configurations along the segment (both ends included) such that no robot point moves more
        than ``resolution`` between consecutive ones."""
        q_u, q_v = np.asarray(q_u, dtype=float), np.asarray(q_v, dtype=float)
        length = float(self.deviation_weights @ np.abs(q_v - q_u))
        n = max(1, int(np.ceil(length / resolution)))
        s = np.linspace(0.0, 1.0, n + 1)
        return q_u + s[:, None] * (q_v - q_u)

    def robot_geom_poses(self, configs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (n, G, 3) and rotation matrices (n, G, 3, 3) of the robot geoms at each configuration."""
        mujoco = self._mujoco
        m, d = self.model, self.data
        adr = self.world.arm_qpos_adr
        rg = self.robot_geoms
        pos = np.empty((len(configs), len(rg), 3))
        mat = np.empty((len(configs), len(rg), 3, 3))
        for k, q in enumerate(configs):
            d.qpos[adr] = q
            mujoco.mj_kinematics(m, d)
            pos[k] = d.geom_xpos[rg]
            mat[k] = d.geom_xmat[rg].reshape(-1, 3, 3)
        return pos, mat

    def object_geom_centres(self, arrangement: Arrangement) -> np.ndarray:
        """World positions of every object geom at ``arrangement``."""
        m = self.model
        owner = self.object_geom_owner
        bp = arrangement.positions[owner]
        bq = arrangement.quaternions[owner]
        return bp + _rotate(bq, m.geom_pos[self.object_geoms])

    # ------------------------------------------------------------------ shortcut

    def clear_of_objects(
        self, configs: np.ndarray, geom_pos: np.ndarray, arrangement: Arrangement, margin: float
    ) -> bool:
        """True iff at every configuration every robot geom is farther than ``margin`` from every object geom
        (MuJoCo signed distance on the collision shapes) with the objects at ``arrangement``."""
        return self.objects_within(configs, geom_pos, arrangement, margin, first_only=True) == 0

    def objects_within(
        self,
        configs: np.ndarray,
        geom_pos: np.ndarray,
        arrangement: Arrangement,
        margin: float,
        first_only: bool = False,
    ) -> int:
        """Bitmask of objects some robot geom comes closer than ``margin`` to at some configuration
        (``first_only``: stop at the first such object; the shortcut only needs to know whether one exists)."""
        found: set[int] = set()
        for _, obj in self._close_pairs(configs, geom_pos, arrangement, margin, nearest_first=True, skip=found):
            found.add(obj)
            if first_only:
                break
        return sum(1 << o for o in found)

    def first_approach(self, configs: np.ndarray, geom_pos: np.ndarray, arrangement: Arrangement, margin: float) -> int:
        """Index of the first configuration at which some robot geom comes closer than ``margin`` to some
        object geom at ``arrangement`` (``len(configs)`` if none does): the sweep before it is contact-free."""
        return next(
            (k for k, _ in self._close_pairs(configs, geom_pos, arrangement, margin, nearest_first=False)), len(configs)
        )

    def _close_pairs(
        self,
        configs: np.ndarray,
        geom_pos: np.ndarray,
        arrangement: Arrangement,
        margin: float,
        nearest_first: bool,
        skip: Container[int] = (),
    ) -> Iterator[tuple[int, int]]:
        """Yield (configuration index, object) for every (configuration, robot geom, object geom) closer than
        ``margin`` (MuJoCo signed distance on the collision shapes), objects in ``skip`` left out. Bounding
        spheres prune the pairs; they come nearest first, or in configuration order."""
        mujoco = self._mujoco
        m, d, w = self.model, self.data, self.world
        if len(self.object_geoms) == 0 or len(configs) == 0:
            return
        oc = self.object_geom_centres(arrangement)
        rb_r = m.geom_rbound[self.robot_geoms]
        rb_o = m.geom_rbound[self.object_geoms]
        gap = (
            np.linalg.norm(geom_pos[:, :, None, :] - oc[None, None], axis=-1)
            - rb_r[None, :, None]
            - rb_o[None, None, :]
        )
        cand = np.argwhere(gap < margin)  # row-major: configuration order
        if nearest_first:
            cand = cand[np.argsort(gap[cand[:, 0], cand[:, 1], cand[:, 2]], kind="stable")]
        w.set_arrangement(d, arrangement)
        owner = self.object_geom_owner
        distmax = max(margin, 1e-3)
        adr = w.arm_qpos_adr
        current = -1
        for k, i, j in cand:
            obj = int(owner[j])
            if obj in skip:
                continue
            if k != current:
                d.qpos[adr] = configs[k]
                mujoco.mj_kinematics(m, d)
                current = k
            if (
                mujoco.mj_geomDistance(m, d, int(self.robot_geoms[i]), int(self.object_geoms[j]), distmax, None)
                < margin
            ):
                yield int(k), obj

    # ------------------------------------------------------------------ certain displacement

    def certain_overlaps(
        self,
        geom_pos: np.ndarray,
        geom_mat: np.ndarray,
        objects: Sequence[MovableObject],
        arrangement: Arrangement,
        erosion: float,
        rotation_tol: float,
        slack: float,
        bounds: np.ndarray | None = None,
    ) -> int:
        """Bitmask of objects that an inner ball of the robot penetrates by more than ``slack`` at some
        configuration for *every* object pose within (position ``erosion`` includes the position tolerance
        and robot deviation; rotation ``rotation_tol``) of ``arrangement``. ``bounds``: each object's
        largest vertex distance from its origin (computed when not given)."""
        if len(self.ball_radius) == 0:
            return 0
        chord = 2.0 * np.sin(rotation_tol / 2.0)
        rb = self.model.geom_rbound[self.robot_geoms]
        ptr = self._ball_ptr
        mask = 0
        for i, obj in enumerate(objects):
            p, q = arrangement.positions[i], arrangement.quaternions[i]
            bound = float(np.linalg.norm(obj.local_vertices(), axis=1).max()) if bounds is None else float(bounds[i])
            # A ball lies inside its geom's bounding sphere, so it can reach within bound + its radius of
            # the origin only if the geom's centre comes within bound + rbound: expand just those (sample, geom) pairs.
            d2 = ((geom_pos - p) ** 2).sum(-1)
            kk, gg = np.nonzero(d2 < (bound + rb[None, :]) ** 2)
            if len(kk) == 0:
                continue
            starts, counts = ptr[gg], ptr[gg + 1] - ptr[gg]
            total = int(counts.sum())
            if total == 0:
                continue
            pair = np.repeat(np.arange(len(kk)), counts)
            ball = np.repeat(starts - (np.cumsum(counts) - counts), counts) + np.arange(total)
            k_of, g_of = kk[pair], gg[pair]
            centres = geom_pos[k_of, g_of] + np.einsum("nij,nj->ni", geom_mat[k_of, g_of], self.ball_centre[ball])
            radii = self.ball_radius[ball]
            near = ((centres - p) ** 2).sum(-1) < (bound + radii) ** 2
            if not near.any():
                continue
            y = _rotate_inv(q[None], centres[near] - p)  # object body frame
            need = erosion + chord * np.linalg.norm(y, axis=1) + slack  # penetration the ball must exceed
            rho = radii[near]
            for shape in obj.shapes:
                sd = shape_signed_distance_upper(shape, y)
                if np.any(rho - sd > need):
                    mask |= 1 << i
                    break
        return mask
