"""Static collision checking for the roadmap: the Panda against the scene's static obstacles, plus self-collision.

Movable objects are ignored here on purpose (they are soft obstacles; the rollouts price them).

Geometry model (sound, conservative). Every collision geometry of the pinocchio Panda model
(link meshes, hand mesh, finger boxes) is replaced by its convex hull, cut into slabs along
its longest axis, and each slab is enclosed in one sphere (centre = slab bounding-box centre,
radius = farthest slab vertex; a ball containing a convex piece's vertices contains the piece).
The union of spheres therefore contains the robot, so "spheres free" implies "robot free".
Static shapes are exact boxes, cylinders and spheres; a static mesh is replaced by its
bounding box in its own frame (again a superset). Self-collision uses the SRDF-enabled link
pairs of ``Robot.geom_model`` (the world model filters robot-robot contacts by contype bits,
so they cannot come from MuJoCo). All of it is numpy-batched over configurations.

Clearance. ``clearance(Q)`` is a lower bound on min(distance robot-statics - margin, distance
between SRDF-enabled link pairs); a configuration is free when it exceeds ``eps``.

Edge checking resolution (how the Cartesian motion between checks is bounded). For a joint
step dq, a point p attached to link j moves at most sum_{i<=j} |dq_i| * dist(p, axis_i). We
bound dist(p, axis_i) over all configurations by the chain length from joint i's origin to p
(sum of the fixed distances between consecutive joint origins, plus |p - origin of p's joint|;
triangle inequality, constant over configurations). This gives per sphere s the Lipschitz
weights R[i, s] and for the whole robot R_i = max_s (R[i, s] + r_s), so M(dq) = sum_i |dq_i| R_i
bounds the Cartesian motion of every robot point. The distance of a link pair (a, b) is frame
invariant, so it changes at most by the motion of b's points in a's frame, which only the
joints after a's joint cause. So a check at q gives a safe radius rho(q) (``safe_steps``):
moving along the edge by less than rho(q) (in the edge's parameter) no sphere moves farther
than its measured clearance minus eps/2, no link pair closes its measured distance, and no robot point
moves more than ``max_step`` (default 0.25 m). Edges are checked at both ends and then by
bisection: a piece between two checks is certified when their safe radii cover it, otherwise
its midpoint is checked. Hence between two consecutive checks every robot point moves at
most the clearance certified at one of them (and at most 2 * max_step in all): the whole
continuous segment is certified free, not only the sampled configurations, without
inflating the statics. An edge is rejected at the first check whose clearance is below
``eps``; midpoints first means colliding edges are rejected after a few checks. The
tests (tests/planning/test_roadmap.py) re-check sampled edges
independently with MuJoCo (mesh convex hulls) and pinocchio (meshes) at 5 mm.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from casco_robot.robot import Robot, default_robot
from casco_robot.scene import Scene
from planning.sphere_model import (
    BatchKinematics,
    CollisionModelError,
    SphereModel,
    _cached_sphere_model,
    _link_pair_table,
    build_sphere_model,
    lipschitz_radii,
    sphere_lipschitz,
)

# the robot's sphere model lives in planning.sphere_model; importable from here too
__all__ = [
    "BatchKinematics",
    "CollisionModelError",
    "CollisionOptions",
    "MujocoStaticChecker",
    "ShapeGroup",
    "SphereModel",
    "StaticCollisionChecker",
    "StaticShape",
    "build_sphere_model",
    "group_statics",
    "lipschitz_radii",
    "sphere_lipschitz",
    "statics_in_base",
]


@dataclass
class CollisionOptions:
    """Settings of the static collision checker.

    margin: clearance (m) demanded from statics beyond the sphere model (already conservative).
    eps: a configuration is free when its clearance exceeds this (m); an edge whose clearance at a
        check falls below it is rejected, so edges grazing an obstacle are not looped on.
    max_step: cap (m) on the Cartesian motion of any robot point between consecutive edge checks.
    slab_ratio: slab thickness relative to a geometry's mean cross-section (smaller = tighter, more spheres).
    """

    margin: float = 0.0
    eps: float = 1e-3
    max_step: float = 0.25
    slab_ratio: float = 0.6
    refine: float = 0.05  # m; ``clearance`` is the sphere model's exact distance below this, a lower bound above
    chunk: int = 8192  # configurations per numpy batch (bounds memory)


@dataclass
class StaticShape:
    """One static primitive in the robot base frame: kind box (half extents), cylinder (radius, half height) or sphere (radius)."""

    kind: str
    R: np.ndarray  # (3,3) shape frame in the base frame
    p: np.ndarray  # (3,)
    size: np.ndarray
    name: str = ""

    def distance(self, X: np.ndarray) -> np.ndarray:
        """Signed distance (negative inside) of points X (...,3) to the shape."""
        if self.kind == "sphere":
            return np.linalg.norm(X - self.p, axis=-1) - self.size[0]
        loc = (X - self.p) @ self.R
        if self.kind == "box":
            q = np.abs(loc) - self.size
        else:
            q = np.stack(
                [np.sqrt(loc[..., 0] ** 2 + loc[..., 1] ** 2) - self.size[0], np.abs(loc[..., 2]) - self.size[1]], -1
            )
        m = np.maximum(q, 0.0)
        return np.sqrt((m * m).sum(-1)) + np.minimum(q.max(-1), 0.0)


class ShapeGroup:
    """All static primitives of one kind, evaluated together: ``distance(X)`` (...,3) -> (...,K), component-wise numpy."""

    def __init__(self, kind: str, shapes: list[StaticShape]) -> None:
        self.kind = kind
        self.R = np.array([s.R for s in shapes]).reshape(-1, 3, 3)
        self.p = np.array([s.p for s in shapes]).reshape(-1, 3)
        self.size = np.array([s.size for s in shapes])
        self.names = [s.name for s in shapes]

    def __len__(self) -> int:
        return len(self.p)

    def distance(self, X: np.ndarray) -> np.ndarray:
        """Signed distance from points X (..., 3) to every shape of the group (..., n); negative inside."""
        dx, dy, dz = (X[..., i, None] - self.p[:, i] for i in range(3))
        if self.kind == "sphere":
            return np.sqrt(dx * dx + dy * dy + dz * dz) - self.size[:, 0]
        R = self.R
        lx = dx * R[:, 0, 0] + dy * R[:, 1, 0] + dz * R[:, 2, 0]
        ly = dx * R[:, 0, 1] + dy * R[:, 1, 1] + dz * R[:, 2, 1]
        lz = dx * R[:, 0, 2] + dy * R[:, 1, 2] + dz * R[:, 2, 2]
        if self.kind == "box":
            q = [np.abs(lx) - self.size[:, 0], np.abs(ly) - self.size[:, 1], np.abs(lz) - self.size[:, 2]]
        else:  # cylinder along its z axis
            q = [np.sqrt(lx * lx + ly * ly) - self.size[:, 0], np.abs(lz) - self.size[:, 1]]
        out = sum(np.maximum(qi, 0.0) ** 2 for qi in q)
        inside = q[0]
        for qi in q[1:]:
            inside = np.maximum(inside, qi)
        return np.sqrt(out) + np.minimum(inside, 0.0)


def group_statics(shapes: list[StaticShape]) -> list[ShapeGroup]:
    """The static shapes grouped by kind, for vectorised distance queries."""
    return [
        ShapeGroup(k, [s for s in shapes if s.kind == k])
        for k in ("box", "cylinder", "sphere")
        if any(s.kind == k for s in shapes)
    ]


def statics_in_base(scene: Scene) -> list[StaticShape]:
    """The scene's static shapes as primitives in the robot base frame (a static mesh becomes its bounding box)."""
    T_base = np.linalg.inv(scene.robot_base.matrix())
    out = []
    for st in scene.statics:
        T_st = T_base @ st.pose.matrix()
        for k, shape in enumerate(st.shapes):
            T = T_st @ shape.pose.matrix()
            name = f"{st.name}:{k}"
            if shape.kind in ("box", "cylinder", "sphere"):
                out.append(
                    StaticShape(shape.kind, T[:3, :3].copy(), T[:3, 3].copy(), np.asarray(shape.size, float), name)
                )
            elif shape.kind == "mesh":
                v = np.asarray(shape.vertices, float)
                if len(v) == 0:
                    raise CollisionModelError(f"static '{st.name}' shape {k}: mesh without vertices")
                lo, hi = v.min(0), v.max(0)  # bounding box in the shape frame: a superset of the mesh
                out.append(
                    StaticShape(
                        "box", T[:3, :3].copy(), T[:3, :3] @ (0.5 * (lo + hi)) + T[:3, 3], 0.5 * (hi - lo), name
                    )
                )
            else:
                raise CollisionModelError(f"static '{st.name}' shape {k}: unknown kind {shape.kind!r}")
    return out


class StaticCollisionChecker:
    """Batched, conservative collision checks of Panda configurations and straight joint-space edges against statics.

    Configurations are (B,7) arrays in the robot's joint order; everything is in the robot base frame.
    ``checks`` counts configurations evaluated (for the benchmark).
    """

    def __init__(self, scene: Scene, robot: Robot | None = None, options: CollisionOptions | None = None) -> None:
        self.robot = robot or default_robot()
        self.options = options or CollisionOptions()
        self.kin = BatchKinematics(self.robot)
        self.spheres = _cached_sphere_model(self.robot, self.options.slab_ratio)
        self.R = lipschitz_radii(self.robot, self.spheres)
        self._Rs = sphere_lipschitz(self.robot, self.spheres)  # (7,S)
        (self._link_slices, self._link_joint, self._link_center, self._link_r, self._pair_a, self._pair_b) = (
            _link_pair_table(self.spheres)
        )
        self._pair_r = self._link_r[self._pair_a] + self._link_r[self._pair_b]
        # (7,P): motion of link b's sphere centres in link a's frame: only joints after a's joint move them
        self._Rp = np.zeros((7, len(self._pair_a)))
        for p, (la, lb) in enumerate(zip(self._pair_a, self._pair_b)):
            b0, b1 = self._link_slices[lb]
            self._Rp[self._link_joint[la] :, p] = self._Rs[self._link_joint[la] :, b0:b1].max(1)
        self._RL = np.stack([self._Rs[:, a0:a1].max(1) for a0, a1 in self._link_slices], 1)  # (7,L) per link
        # sphere centres followed by link bounding centres, transformed together per joint
        self._all_centers = np.concatenate([self.spheres.centers, self._link_center])
        all_joint = np.concatenate([self.spheres.joint, self._link_joint])
        self._joint_groups = [
            (int(j), np.flatnonzero(all_joint == j), self._all_centers[all_joint == j].T.copy())
            for j in np.unique(all_joint)
        ]
        self.statics = statics_in_base(scene)
        self._groups = group_statics(self.statics)
        self.q_min, self.q_max = self.robot.q_min, self.robot.q_max
        self.checks = 0

    # ---------------------------------------------------------------- configurations

    def sphere_centers(self, Q: np.ndarray) -> np.ndarray:
        """(B,S,3) sphere centres in the base frame (also keeps the link bounding centres for the self broadphase)."""
        R, p = self.kin.joint_frames(Q)
        S = len(self.spheres.radii)
        out = np.empty((len(R), self._all_centers.shape[0], 3))
        B = len(R)
        for j, idx, cT in self._joint_groups:
            out[:, idx] = np.swapaxes((R[:, j].reshape(-1, 3) @ cT).reshape(B, 3, -1), 1, 2) + p[:, j, None]
        self._link_world = out[:, S:]
        return out[:, :S]

    def _static_distance(
        self, C: np.ndarray, scale: np.ndarray, cap: np.ndarray | float, slack: float = 0.0
    ) -> np.ndarray:
        """(B,L) lower bounds per link on its distance to the statics, minus the margin.

        Broadphase: each link's bounding sphere against all static shapes. A link's spheres are
        checked one by one only where it matters: for the link minimising (d - slack) / scale in
        a row while that ratio is below ``cap`` (repeated until the minimiser is exact), and for
        links whose bound is below ``eps``. So min over links of (d - slack) / scale is exact
        wherever it is below ``cap``, and so is the clearance wherever it is below ``eps``.
        """
        r, G = self.spheres.radii, self._link_world
        B, L = G.shape[:2]
        d = np.full((B, L), np.inf)
        for group in self._groups:
            np.minimum(d, (group.distance(G) - self._link_r[:, None]).min(-1), out=d)
        d -= self.options.margin
        refined = np.zeros((B, L), bool)
        rows_all = np.arange(B)

        def refine(mask: np.ndarray) -> None:
            for l in np.flatnonzero(mask.any(0)):
                rows = np.flatnonzero(mask[:, l])
                a0, a1 = self._link_slices[l]
                fine = np.full(len(rows), np.inf)
                for group in self._groups:
                    np.minimum(fine, (group.distance(C[rows, a0:a1]) - r[a0:a1, None]).min(axis=(1, 2)), out=fine)
                d[rows, l] = fine - self.options.margin
                refined[rows, l] = True

        cap = np.broadcast_to(np.asarray(cap, float), (B,))
        for _ in range(L):
            val = (d - slack) / scale
            j = val.argmin(1)
            m = (val[rows_all, j] < cap) & ~refined[rows_all, j]
            if not m.any():
                break
            mask = np.zeros((B, L), bool)
            mask[rows_all[m], j[m]] = True
            refine(mask)
        refine((d <= self.options.eps) & ~refined)
        return d

    def _self_distance(self, C: np.ndarray, needed: np.ndarray) -> np.ndarray:
        """(B,P) lower bounds on the distance of each SRDF-enabled link pair.

        Each link's spheres are enclosed in one bounding sphere; a link pair keeps that (smaller,
        still valid) bound where it is at least ``needed`` (B,P) (no more precision is used there)
        and is refined sphere by sphere elsewhere.
        """
        r = self.spheres.radii
        G = self._link_world
        coarse = np.linalg.norm(G[:, self._pair_a] - G[:, self._pair_b], axis=-1) - self._pair_r
        low = coarse < needed
        for p in np.flatnonzero(low.any(0)):
            near = np.flatnonzero(low[:, p])
            (a0, a1), (b0, b1) = self._link_slices[self._pair_a[p]], self._link_slices[self._pair_b[p]]
            diff = C[near, a0:a1, None, :] - C[near, None, b0:b1, :]
            fine = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff)) - r[a0:a1, None] - r[None, b0:b1]
            coarse[near, p] = fine.reshape(len(near), -1).min(-1)
        return coarse

    def clearance(self, Q: np.ndarray) -> np.ndarray:
        """(B,) lower bound (m) on the distance between the robot and statics and between SRDF-enabled link pairs."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.empty(len(Q))
        ch = self.options.chunk
        for a in range(0, len(Q), ch):
            C = self.sphere_centers(Q[a : a + ch])
            ds = self._static_distance(C, np.ones((1, self._link_r.size)), self.options.refine).min(-1)
            dp = (
                self._self_distance(C, np.minimum(ds, self.options.refine)[:, None]).min(-1)
                if self._pair_a.size
                else np.inf
            )
            out[a : a + ch] = np.minimum(ds, dp)
        self.checks += len(Q)
        return out

    def safe_steps(self, Q: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For configurations Q (B,7) moving along D (B,7): (clearance (B,), largest safe parameter step (B,)).

        Moving by t * D with t below the step keeps every sphere's clearance positive: a sphere
        with static clearance d_s moves at most t * sum_i |D_i| R[i, s] (planning.collision
        docstring); a link pair (a, b) changes its distance at most by the motion of b's spheres
        in a's frame, which only joints after a's joint cause. The step is also capped so that
        no robot point moves more than ``max_step``.
        """
        Q, D = np.atleast_2d(Q), np.atleast_2d(D)
        clear, step = np.empty(len(Q)), np.empty(len(Q))
        ch = self.options.chunk
        absD = np.abs(D)
        slack = 0.5 * self.options.eps  # certified pieces keep at least eps/2 of clearance, not merely touch
        for a in range(0, len(Q), ch):
            C = self.sphere_centers(Q[a : a + ch])
            Ad = absD[a : a + ch]
            t = self.options.max_step / np.maximum(Ad @ self.R, 1e-12)
            ML = np.maximum(Ad @ self._RL, 1e-12)
            ds = self._static_distance(C, ML, t, slack)
            t = np.minimum(t, ((ds - slack) / ML).min(-1))
            c = ds.min(-1)
            if self._pair_a.size:
                Mp = np.maximum(Ad @ self._Rp, 1e-12)
                dp = self._self_distance(
                    C, np.maximum(t[:, None] * Mp, 2.0 * self.options.eps)
                )  # exact near eps: no false hits
                t = np.minimum(t, ((dp - slack) / Mp).min(-1))
                c = np.minimum(c, dp.min(-1))
            clear[a : a + ch], step[a : a + ch] = c, t
        self.checks += len(Q)
        return clear, step

    def hand_clearance(self, T_tcp: np.ndarray) -> float:
        """Static clearance (m) of the spheres on the last joint (link7, hand, fingers) for a TCP pose (4x4, base frame).

        A necessary condition for any configuration reaching that TCP pose to be free; needs no IK.
        """
        T7 = np.asarray(T_tcp, dtype=float) @ np.linalg.inv(self.kin.tcp)
        s = self.spheres
        on7 = s.joint == 7
        C = s.centers[on7] @ T7[:3, :3].T + T7[:3, 3]
        d = min((float((g.distance(C) - s.radii[on7, None]).min()) for g in self._groups), default=np.inf)
        return d - self.options.margin

    def config_free(self, Q: np.ndarray) -> np.ndarray:
        """(B,) bool: within joint limits and collision-free against statics and itself."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        ok = np.all((Q >= self.q_min) & (Q <= self.q_max), axis=1)
        return ok & (self.clearance(Q) > self.options.eps)

    def is_free(self, q: np.ndarray) -> bool:
        """True if configuration q is free of static and self collisions."""
        return bool(self.config_free(np.asarray(q, dtype=float)[None])[0])

    # ---------------------------------------------------------------- edges

    def motion_bound(self, dQ: np.ndarray) -> np.ndarray:
        """(B,) bound (m) on the Cartesian motion of any robot point for the joint displacements dQ (B,7)."""
        return np.abs(np.atleast_2d(dQ)) @ self.R

    @overload
    def edges_free(
        self,
        QA: np.ndarray,
        QB: np.ndarray,
        return_checks: Literal[False] = False,
        on_progress: Callable[[int], object] | None = None,
    ) -> np.ndarray: ...

    @overload
    def edges_free(
        self,
        QA: np.ndarray,
        QB: np.ndarray,
        return_checks: Literal[True],
        on_progress: Callable[[int], object] | None = None,
    ) -> tuple[np.ndarray, list[tuple[int, float]]]: ...

    def edges_free(
        self,
        QA: np.ndarray,
        QB: np.ndarray,
        return_checks: bool = False,
        on_progress: Callable[[int], object] | None = None,
    ) -> np.ndarray | tuple[np.ndarray, list[tuple[int, float]]]:
        """(E,) bool: the straight segments QA[e] -> QB[e] are certified collision-free.

        Bisection with certification: every checked parameter t gets a safe radius rho(t)
        (``safe_steps``); a piece [t0, t1] between checks is certified when rho(t0) + rho(t1) >=
        t1 - t0 (the two certified intervals cover it), else its midpoint is checked next. An
        edge dies at the first check with clearance below ``eps``: colliding edges are usually
        found at the first midpoints. With ``return_checks`` also the list of (edge, t) checked;
        ``on_progress(n)`` gets the number of edges decided in each round.
        """
        QA, QB = np.atleast_2d(QA).astype(float), np.atleast_2d(QB).astype(float)
        D = QB - QA
        E = len(QA)
        eps = self.options.eps
        c, rho = self.safe_steps(np.concatenate([QA, QB]), np.concatenate([D, D]))
        alive = (c[:E] > eps) & (c[E:] > eps)
        log = [(e, 0.0) for e in range(E)] + [(e, 1.0) for e in range(E)] if return_checks else None
        # pieces still to certify: edge, t0, t1, rho(t0), rho(t1)
        e = np.flatnonzero(alive)
        t0, t1, r0, r1 = np.zeros(len(e)), np.ones(len(e)), rho[:E][e], rho[E:][e]
        open_ = r0 + r1 < 1.0
        e, t0, t1, r0, r1 = e[open_], t0[open_], t1[open_], r0[open_], r1[open_]
        undecided = np.zeros(E, bool)
        undecided[e] = True
        if on_progress is not None:
            on_progress(E - int(undecided.sum()))
        while len(e):
            tm = 0.5 * (t0 + t1)
            cm, rm = self.safe_steps(QA[e] + tm[:, None] * D[e], D[e])
            if log is not None:
                log += list(zip(e.tolist(), tm.tolist()))
            alive[e[cm <= eps]] = False
            e2 = np.concatenate([e, e])
            a2, b2 = np.concatenate([t0, tm]), np.concatenate([tm, t1])
            ra, rb = np.concatenate([r0, rm]), np.concatenate([rm, r1])
            keep = alive[e2] & (ra + rb < b2 - a2)
            e, t0, t1, r0, r1 = e2[keep], a2[keep], b2[keep], ra[keep], rb[keep]
            still = np.zeros(E, bool)
            still[e] = True
            if on_progress is not None:
                on_progress(int((undecided & ~still).sum()))
            undecided = still
        return (alive, log) if log is not None else alive  # log is kept exactly when return_checks

    def segment_collision(self, q_from: np.ndarray, q_to: np.ndarray) -> str | None:
        """None when the straight joint segment ``q_from`` -> ``q_to`` is certified free (``edges_free``);
        else one phrase saying where it is not: the fraction of the way, the joints there, and what the
        sphere model touches (the nearest static shape, or the arm itself). For motions the roadmap did
        not certify: the executor's move to a plan's start, re-sync segments and recovery back-offs."""
        qa = np.asarray(q_from, dtype=float).reshape(1, 7)
        qb = np.asarray(q_to, dtype=float).reshape(1, 7)
        free, checked = self.edges_free(qa, qb, return_checks=True)
        if bool(free[0]):
            return None
        # where it first fails: samples no robot point moves more than 1 cm between, then the checks made
        n = int(np.ceil(float(self.motion_bound(qb - qa)[0]) / 0.01))
        ts = np.unique(np.concatenate([np.linspace(0.0, 1.0, max(n, 1) + 1), [t for _, t in checked]]))
        Q = qa + ts[:, None] * (qb - qa)
        c = self.clearance(Q)
        bad = np.flatnonzero(c <= self.options.eps)
        k = int(bad[0]) if len(bad) else int(np.argmin(c))
        q = Q[k]
        return f"at {ts[k] * 100:.0f} % of the way (joints {np.round(q, 3).tolist()}) it {self._what_is_hit(q)}"

    def _what_is_hit(self, q: np.ndarray) -> str:
        """What the sphere model at ``q`` comes closest to: a static shape (named) or the arm itself."""
        C = self.sphere_centers(q[None])[0]
        r = self.spheres.radii
        best, name = np.inf, ""
        for group in self._groups:
            d = (group.distance(C) - r[:, None]).min(0) - self.options.margin  # per shape of the group
            i = int(np.argmin(d))
            if d[i] < best:
                best, name = float(d[i]), group.names[i]
        pairs = self.spheres.self_pairs
        self_d, links = np.inf, ("", "")
        if len(pairs):
            gap = np.linalg.norm(C[pairs[:, 0]] - C[pairs[:, 1]], axis=-1) - r[pairs[:, 0]] - r[pairs[:, 1]]
            j = int(np.argmin(gap))
            self_d = float(gap[j])
            if self.spheres.link:
                links = (self.spheres.link[pairs[j, 0]], self.spheres.link[pairs[j, 1]])
        if self_d < best:
            return f"collides with itself ({links[0]} and {links[1]}: {_gap(self_d)})"
        return f"hits the static obstacle {name.rsplit(':', 1)[0]!r} ({_gap(best)})"


def _gap(d: float) -> str:
    """A sphere-model distance as words: how deep inside, or how close."""
    return f"{-d * 1000:.0f} mm inside" if d < 0 else f"{d * 1000:.1f} mm away, within the checker's margin"


class MujocoStaticChecker:
    """Independent reference checker: MuJoCo (convex hulls of the link meshes) robot vs statics + pinocchio self-collision.

    One configuration at a time; used to verify roadmaps and to compare speed.
    """

    def __init__(self, scene: Scene, robot: Robot | None = None) -> None:
        import dataclasses

        import mujoco

        from casco_robot.scene import Goal
        from casco_robot.world import build_spec

        self.robot = robot or default_robot()
        bare = dataclasses.replace(scene, objects=[], goal=Goal.joints(scene.q_start))
        self.model = build_spec(bare).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        robot_bodies = {i for i in range(m.nbody) if m.body(i).name.startswith("panda_")}
        self.geom_is_robot = np.array([m.geom_bodyid[g] in robot_bodies for g in range(m.ngeom)])
        self.qadr = np.array([m.jnt_qposadr[m.joint(f"panda_joint{i}").id] for i in range(1, 8)])
        self._mj = mujoco
        self.checks = 0

    def static_collision(self, q: np.ndarray) -> bool:
        """True if the robot at q touches a static obstacle in MuJoCo's collision model."""
        mj, d = self._mj, self.data
        d.qpos[self.qadr] = q
        mj.mj_kinematics(self.model, d)
        mj.mj_collision(self.model, d)
        self.checks += 1
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < 0 and self.geom_is_robot[c.geom1] != self.geom_is_robot[c.geom2]:
                return True
        return False

    def is_free(self, q: np.ndarray) -> bool:
        """True if q is free of static collisions (MuJoCo) and self collisions."""
        q = np.asarray(q, dtype=float)
        return not self.static_collision(q) and not self.robot.self_collision(q)
