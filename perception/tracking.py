"""Object tracking from the camera between edges: every known object's pose from a new frame.

After an executed edge the executor needs the *observed* arrangement (the paper's
discrepancy-triggered replanning). The tracker registers each object's model (its perceived
convex parts, sampled on the surface) to the new frame's points, starting from a prior pose
(the plan's predicted pose after the edge, and the last tracked pose as a second hypothesis):

1. The frame's points in the base frame, cropped, voxelized; the support's own points dropped
   (the supports of the first perception are kept: the table does not move).
2. Coarse to fine (``max_correspondence`` stages): every point goes to the object whose
   camera-facing model surface is nearest (objects compete for points, so a neighbour's
   points do not drag a pose); each object's points are registered to its model with Open3D's
   ICP (point-to-point on the coarse stage, point-to-plane after).
3. A cylinder's spin about its own axis is unobservable: it is taken from the prior, so only
   what the camera can see (position, tilt) can raise a discrepancy.
4. Events: *vanished* (too few points, and the camera sees past the place where the object
   should be), *occluded* (too few points because something is in front: the prior is kept),
   *fell* (its axis tilted more than ``fell_tilt`` from the start, or it is below its support),
   *appeared* (a cluster of points no known object explains).

Given the arm's joints, the points on or within ``arm_margin`` of the arm's links (forward
kinematics, perception.arm) are dropped first: the arm's own points are neither taken for an
object nor pull one's ICP, nor reported as an appeared object.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from casco_robot.geometry import matrix_to_quat, quat_to_matrix
from casco_robot.scene import Arrangement, Scene
from perception.footprint import polygon_inside_distance
from perception.frames import Frame, measured_depth
from perception.observation import Appeared, Observation, TrackedObject
from perception.pointcloud import crop_mask, voxel_downsample
from perception.segmentation import euclidean_clusters
from perception.segments import SegmentationOptions, SupportPlane
from perception.tracking_geometry import _despin, _is_cylinder, _pose_T, _rx, _rz, _surface_samples, _transform

# The observation's types live in perception.observation, the camera observer in perception.observer,
# the model geometry in perception.tracking_geometry; the public names are importable from here too.
__all__ = [
    "Appeared",
    "ObjectTracker",
    "Observation",
    "TrackedObject",
    "TrackingOptions",
]

if TYPE_CHECKING:
    from perception.arm import ArmModel


@dataclass
class TrackingOptions:
    """Registration settings (lengths in meters)."""

    voxel: float = 0.004
    # every 2nd pixel: 4.3 mm apart at 1 m for the simulated camera (640 px over 69 deg, fx 466 px), about one voxel
    pixel_stride: int = 2
    model_spacing: float = 0.004  # surface sample spacing of each object's model
    max_correspondence: tuple[float, ...] = (0.015, 0.006)  # ICP stages, coarse to fine
    lost_violation: float = 0.25  # share of an object's visible model the camera sees past: lost, search again
    search_radius: float = 0.15  # m, planar re-detection range around the prior
    # not found there (a push the prediction missed can carry an object farther): the few unexplained
    # clusters within this range whose size fits best are tried, and a place is kept only if the
    # model's visible surface mostly lies on measured depth (far_match of it)
    far_radius: float = 0.5
    far_candidates: int = 3
    far_match: float = 0.6  # of the visible model's points not hidden by something nearer
    far_height: float = 0.015  # m, largest height change of an upright re-detection (it stands on its support)
    iterations: int = 20  # ICP iterations per stage
    min_points: int = 30  # fewer assigned voxels: the object is not seen (occluded or vanished)
    see_through: float = 0.02  # measured depth this far behind the model surface: the camera sees past it
    fell_tilt: float = math.radians(45.0)
    appear_distance: float = 0.02  # points farther than this from every model may be a new object
    appear_min_voxels: int = 40
    arm_margin: float = 0.015  # points this close to an arm link (or inside one) are the arm's
    # chromaticity (r, g, b over their sum) of an object's points farther than this from its perceived
    # color: the registration sits on another object (look-alike shapes pushed in a row shift by one)
    color_tolerance: float = 0.06
    # registered on fewer than this share of the voxels it showed when last tracked: the fit may sit on a
    # remnant of the object or a neighbour (a sweep the prediction missed); the search then looks for a
    # place that explains the measured depth better (else the registration stands: it may be occluded)
    weak_fit: float = 0.25
    seed: int = 0


@dataclass
class _Fit:
    """One observation's registration: per object its pose, the voxels assigned to it and its ICP
    RMSE (of the last stage), and each point's object (-1: none)."""

    poses: list[np.ndarray]
    counts: np.ndarray
    rmse: np.ndarray
    owner: np.ndarray


class ObjectTracker:
    """Tracks the objects of ``scene`` (the perceived scene) in new frames (see the module docstring).

    ``supports``: the support planes of the first perception (None: detected in each frame).
    """

    def __init__(
        self,
        scene: Scene,
        supports: list[SupportPlane] | None = None,
        options: TrackingOptions | None = None,
        segmentation: SegmentationOptions | None = None,
    ) -> None:
        self.scene = scene
        self.options = options or TrackingOptions()
        self.seg = segmentation or SegmentationOptions()
        self.supports = supports
        rng = np.random.default_rng(self.options.seed)
        self.models = [_surface_samples(o, self.options.model_spacing, rng) for o in scene.objects]
        rgb = np.array([o.rgba[:3] for o in scene.objects], dtype=float).reshape(-1, 3)
        self.colors = rgb / np.maximum(rgb.sum(axis=1, keepdims=True), 1e-9)  # perceived chromaticity
        self.start = scene.arrangement()
        self.last = self.start
        self.history: list[Observation] = []
        self.seen = np.zeros(len(scene.objects))  # voxels each object showed when last tracked
        self._arm: ArmModel | None = None
        self._chroma = np.zeros((0, 3))  # of the points _object_points returned last

    @property
    def arm(self) -> ArmModel:
        """The arm model that masks the arm's points (perception.arm.ArmModel at the scene's robot base)."""
        if self._arm is None:
            from perception.arm import ArmModel

            self._arm = ArmModel.of_scene(self.scene, self.options.arm_margin)
        return self._arm

    # ------------------------------------------------------------------ points

    def _object_points(
        self, frames: list[Frame], arm_q: np.ndarray | None = None
    ) -> tuple[np.ndarray, list[SupportPlane]]:
        """Voxelized points above a support (within the object height band, inside its footprint),
        without the arm's (at joints ``arm_q``; None: nothing masked)."""
        s, st = self.seg, self.options.pixel_stride
        pts_f: list[np.ndarray] = []
        rgb_f: list[np.ndarray] = []
        for f in frames:
            K = f.intrinsics
            d = f.depth[::st, ::st].astype(np.float64)
            v, u = np.nonzero(np.isfinite(d) & (d > 0))
            z = d[v, u]
            pc = np.stack([(u * st - K.cx) / K.fx * z, (v * st - K.cy) / K.fy * z, z], axis=1)
            pts_f.append(_transform(f.T_base_camera, pc))
            rgb_f.append(f.color[::st, ::st][v, u].astype(np.float64))
        pts, rgb = np.concatenate(pts_f), np.concatenate(rgb_f)
        inside = crop_mask(pts, s.crop_lower, s.crop_upper)
        pts, rgb = pts[inside], rgb[inside]
        vox, inv = voxel_downsample(pts, self.options.voxel)
        col = np.stack([np.bincount(inv, weights=rgb[:, k], minlength=len(vox)) for k in range(3)], axis=1)
        chroma = col / np.maximum(col.sum(axis=1, keepdims=True), 1e-9)
        supports = self.supports
        if supports is None:
            from perception.segmentation import detect_supports

            supports = detect_supports(vox, s)
        keep = np.zeros(len(vox), dtype=bool)
        for sp in supports:
            h = sp.signed_height(vox)
            keep |= (
                (polygon_inside_distance(vox[:, :2], sp.hull_xy) >= -s.voxel)
                & (h >= s.min_object_height)
                & (h <= s.max_object_height)
            )
        vox, chroma = vox[keep], chroma[keep]
        if arm_q is not None:
            off_arm = ~self.arm.mask(vox, arm_q)
            vox, chroma = vox[off_arm], chroma[off_arm]
        self._chroma = chroma  # of the points returned, for _color_off and the search
        return vox, supports

    def _color_off(self, C: np.ndarray, owner: np.ndarray, i: int) -> float:
        """Chromaticity distance between the points the registration gave object ``i`` (``owner``)
        and its perceived color (0 when too few points to tell)."""
        on = owner == i
        if on.sum() < self.options.min_points:
            return 0.0
        return float(np.linalg.norm(C[on].mean(axis=0) - self.colors[i]))

    def _visible_model(self, T: np.ndarray, i: int, eyes: np.ndarray, every: int = 1) -> np.ndarray:
        """The object's model points at pose ``T`` that face a camera (for a convex part: the visible
        side); ``every``: every n-th model point only (scoring many candidate places)."""
        p = _transform(T, self.models[i][0][::every])
        n = self.models[i][1][::every] @ T[:3, :3].T
        if len(eyes) == 1:
            to_eye = eyes[0] - p
        else:
            to_eye = eyes[np.argmin(np.linalg.norm(p[:, None] - eyes[None], axis=2), axis=1)] - p
        return p[np.einsum("ij,ij->i", n, to_eye) > 0]

    def _icp(self, src: np.ndarray, target: np.ndarray, corr: float) -> tuple[np.ndarray, float]:
        """Rigid transform of ``src`` onto ``target`` (point-to-point ICP, Open3D) and the inlier RMSE."""
        import open3d as o3d

        reg = o3d.pipelines.registration
        a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
        b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
        r = reg.registration_icp(
            a,
            b,
            corr,
            np.eye(4),
            reg.TransformationEstimationPointToPoint(),
            reg.ICPConvergenceCriteria(max_iteration=self.options.iterations),
        )
        return np.asarray(r.transformation), float(r.inlier_rmse)

    def _apply(self, A: np.ndarray, T: np.ndarray, i: int) -> np.ndarray:
        """The object's pose after the observed points moved by ``A`` onto its model at ``T``."""
        Tn = np.linalg.inv(A) @ T
        if _is_cylinder(self.scene.objects[i]):
            Tn[:3, :3] = _despin(Tn[:3, :3], T[:3, :3], self.scene.objects[i].shapes[0].pose.matrix()[:3, 2])
        return Tn

    def _register(
        self,
        P: np.ndarray,
        T_init: list[np.ndarray],
        eyes: np.ndarray,
        compete: list[int] | None = None,
        active: list[int] | None = None,
    ) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
        """Coarse-to-fine competitive ICP: the ``compete`` objects (default all) share out the points,
        the ``active`` ones (default: all competing) are registered to theirs. Returns poses,
        assigned counts and RMSEs (of the active objects; 0 / nan for the others) and each point's
        object on the last stage (-1: none)."""
        from scipy.spatial import cKDTree

        T = [t.copy() for t in T_init]
        n_obj = len(T)
        compete = list(range(n_obj)) if compete is None else compete
        active_set = set(compete if active is None else active)
        counts = np.zeros(n_obj, dtype=int)
        rmse = np.full(n_obj, np.nan)
        owner = np.full(len(P), -1)
        for corr in self.options.max_correspondence:
            vis = [self._visible_model(T[i], i, eyes) for i in compete]
            allp = np.concatenate(vis) if vis else np.zeros((0, 3))
            own = np.concatenate([np.full(len(v), i) for i, v in zip(compete, vis)]) if vis else np.zeros(0, dtype=int)
            if len(P) == 0 or len(allp) == 0:
                break
            dist, j = cKDTree(allp).query(P, distance_upper_bound=corr)
            owner = np.where(np.isfinite(dist), own[np.minimum(j, len(own) - 1)], -1)
            for i, v in zip(compete, vis):
                if i not in active_set:
                    continue
                src = P[owner == i]
                counts[i] = len(src)
                if len(src) < self.options.min_points:
                    rmse[i] = np.nan
                    continue
                A, rmse[i] = self._icp(src, v, corr)
                T[i] = self._apply(A, T[i], i)
        return T, counts, rmse, owner

    def _depth_check(self, frames: list[Frame], pts: np.ndarray) -> tuple[int, int, int]:
        """Model points against the measured depth: (matched, occluded: something in front, violated:
        the camera sees past the point). Missing depth is a dropout, not evidence."""
        tol = self.options.see_through
        match = front = viol = 0
        for f in frames:
            inside, z, d = measured_depth(f, pts)
            d, zz = d[inside], z[inside]
            has = d > 0
            match += int((has & (np.abs(d - zz) <= tol)).sum())
            front += int((has & (d < zz - tol)).sum())
            viol += int((has & (d > zz + tol)).sum())
        return match, front, viol

    def _search(
        self,
        frames: list[Frame],
        P: np.ndarray,
        C: np.ndarray,
        labels: np.ndarray,
        T0: np.ndarray,
        i: int,
        eyes: np.ndarray,
        far_stage: bool = False,
        tipped: bool = True,
    ) -> tuple[np.ndarray, float, float]:
        """Re-detection of a lost object among the points ``P`` no other object explains (those with
        ``labels`` >= 0) that have the object's color (``color_tolerance``), clustered again. Each
        cluster and its halves and thirds (k-means: look-alikes pushed together) are candidate
        pieces. The ``2 * far_candidates`` pieces of best size (against the visible model's) within
        ``search_radius`` of ``T0`` are tried (the visible model's centroid moved onto the piece's, a
        few yaws for non-cylinders, and tipped over unless not ``tipped``); with ``far_stage`` instead the
        ``far_candidates`` best-sized pieces within ``far_radius`` (upright only). The candidate
        whose visible model best agrees with the measured depth (matches minus twice the points the
        camera sees past) is refined by ICP on the points near it. Returns the pose, its violation
        share and its match share (of the visible model's points nothing nearer hides)."""
        from scipy.cluster.vq import kmeans2

        o = self.options
        if len(P) < o.min_points:
            return T0, 1.0, 0.0
        # upright at a few yaws, and tipped over (lying on a side, lowest point where it was)
        upright = [_rz(y) @ T0[:3, :3] for y in ((0.0,) if _is_cylinder(self.scene.objects[i]) else (0.0, -0.4, 0.4))]
        tip = [_rz(y) @ _rx(math.pi / 2) @ T0[:3, :3] for y in np.arange(4) * math.pi / 4]
        low = _transform(T0, self.models[i][0])[:, 2].min()
        # only the free points of the object's color: objects pushed together into one clump separate by color
        free = (labels >= 0) & (np.linalg.norm(C - self.colors[i], axis=1) <= o.color_tolerance)
        Pf = P[free]
        if len(Pf) < o.min_points:
            return T0, 1.0, 0.0
        labels = euclidean_clusters(Pf, self.seg.cluster_eps)
        sizes_all = np.bincount(labels)
        # the voxels it showed when last tracked, else half its visible model (neighbours hide part of it)
        n_vis = self.seen[i] if self.seen[i] > 0 else 0.5 * len(self._visible_model(T0, i, eyes))
        n_vis = max(float(n_vis), 1.0)
        centroids: dict[int, np.ndarray] = {}
        sizes: dict[int, int] = {}
        for cl in np.nonzero(sizes_all >= o.min_points)[0]:
            idx = np.nonzero(labels == cl)[0]
            # a cluster may be this object alone or it and one or two look-alikes (the visible share
            # of each is unknown): the whole, and its halves and thirds, are candidates
            for k in range(1, 4):
                if k > 1 and len(idx) < 0.5 * k * n_vis:
                    break
                parts = kmeans2(Pf[idx, :2], k, seed=o.seed, minit="++")[1] if k > 1 else np.zeros(len(idx), dtype=int)
                for j in range(k):
                    sub = idx[parts == j]
                    if len(sub) >= o.min_points:
                        key = len(centroids)
                        centroids[key], sizes[key] = Pf[sub].mean(axis=0), len(sub)
        dist = {c: float(np.linalg.norm(x[:2] - T0[:2, 3])) for c, x in centroids.items()}
        near = sorted(
            (c for c in centroids if dist[c] <= o.search_radius), key=lambda c: abs(math.log(sizes[c] / n_vis))
        )
        near = near[: 2 * o.far_candidates]
        far = [c for c in centroids if o.search_radius < dist[c] <= o.far_radius]
        far = sorted(far, key=lambda c: abs(math.log(sizes[c] / n_vis)))[: o.far_candidates]
        # far away only upright: a tipped-over pose can be fitted onto almost any low cluster
        stage, rots = (far, upright) if far_stage else (near, upright + (tip if tipped else []))
        scored: list[tuple[float, int, np.ndarray]] = []  # the best rotation per piece
        for c in stage:
            best, best_T = -np.inf, T0  # the first rotation always replaces both (its score is finite)
            for R in rots:
                T = T0.copy()
                T[:3, :3] = R
                T[2, 3] += low - _transform(T, self.models[i][0])[:, 2].min()
                vis = self._visible_model(T, i, eyes, 4)
                T[:2, 3] += centroids[c][:2] - vis.mean(axis=0)[:2]
                m, _, v = self._depth_check(frames, self._visible_model(T, i, eyes, 4))
                if m - 2 * v > best:
                    best, best_T = m - 2 * v, T
            scored.append((best, c, best_T))
        # the two best places are refined; the first that is consistent is kept
        for _, _c, T in sorted(scored, key=lambda x: -x[0])[:2]:
            T = self._refine(Pf, T, i, eyes, (0.03, *o.max_correspondence))
            m, f, v = self._depth_check(frames, self._visible_model(T, i, eyes))
            viol = v / max(m + f + v, 1)
            # match share of the unhidden visible model: a re-found object often stands behind others
            match = m / max(m + v, 1)
            # standing (axis within fell_tilt) on the support it stood on, or tipped over near it:
            # upright but sunk or raised means ICP pushed the model into the table or onto another
            up = float((T[:3, :3] @ self._axis(i)) @ (T0[:3, :3] @ self._axis(i)))
            standing = up >= math.cos(o.fell_tilt) and abs(T[2, 3] - T0[2, 3]) <= o.far_height
            ok = viol <= o.lost_violation and (standing or not far_stage and up < math.cos(o.fell_tilt))
            if ok and (not far_stage or match >= o.far_match):
                return T, viol, match
        return T0, 1.0, 0.0

    def _refine(
        self, P: np.ndarray, T: np.ndarray, i: int, eyes: np.ndarray, stages: tuple[float, ...] | None = None
    ) -> np.ndarray:
        """ICP of object ``i`` alone on the points ``P`` near its visible model, coarse to fine."""
        from scipy.spatial import cKDTree

        for corr in stages or self.options.max_correspondence:
            vis = self._visible_model(T, i, eyes)
            d, _ = cKDTree(vis).query(P, distance_upper_bound=corr)
            src = P[np.isfinite(d)]
            if len(src) < self.options.min_points:
                break
            A, _ = self._icp(src, vis, corr)
            T = self._apply(A, T, i)
        return T

    def _violation(self, frames: list[Frame], T: np.ndarray, i: int, eyes: np.ndarray) -> float:
        m, f, v = self._depth_check(frames, self._visible_model(T, i, eyes))
        return v / max(m + f + v, 1)

    def _unseen_status(self, frames: list[Frame], T: np.ndarray, i: int) -> str:
        """Why an object has no points: "occluded" when most of the depth measured where its model
        projects lies in front of it, else "vanished" (the camera sees past it, or nothing is there)."""
        pts = _transform(T, self.models[i][0])
        front = total = 0
        for f in frames:
            inside, z, d = measured_depth(f, pts)
            total += int(inside.sum())
            front += int((inside & (d > 0) & (d < z - self.options.see_through)).sum())
        return "occluded" if total > 0 and front > 0.5 * total else "vanished"

    def observe(
        self, frames: Frame | list[Frame], prior: Arrangement | None = None, arm_q: np.ndarray | None = None
    ) -> Observation:
        """The tracked arrangement in ``frames``, starting from ``prior`` (the predicted arrangement;
        None: the last tracked one). An object whose registered model the camera sees past
        (``lost_violation``) is searched for again among the points no other object explains.
        ``arm_q``: the arm's joints when the frames were taken (its points are masked; None: not masked)."""
        frames = [frames] if isinstance(frames, Frame) else list(frames)
        t0 = time.perf_counter()
        phases: dict[str, float] = {}
        o = self.options
        n_obj = len(self.scene.objects)
        P, supports = self._object_points(frames, arm_q)
        phases["points"] = time.perf_counter() - t0
        eyes = np.array([f.T_base_camera[:3, 3] for f in frames])
        x = prior if prior is not None else self.last
        T_init = [_pose_T(x.positions[i], x.quaternions[i]) for i in range(n_obj)]
        fit = _Fit(*self._register(P, T_init, eyes))
        lost = [i for i in range(n_obj) if self._off(frames, fit, i, eyes)]
        weak = [i for i in range(n_obj) if i not in lost and fit.counts[i] < o.weak_fit * self.seen[i]]
        phases["register"] = time.perf_counter() - t0 - phases["points"]
        if (lost or weak) and len(P):
            self._search_again(frames, P, fit, T_init, lost, weak, eyes)
        phases["search"] = time.perf_counter() - t0 - phases["points"] - phases["register"]
        start_up = [quat_to_matrix(self.start.quaternions[i]) @ self._axis(i) for i in range(n_obj)]
        positions, quats, tracked = [], [], []
        for i, obj in enumerate(self.scene.objects):
            Ti, status = self._status(frames, P, fit, T_init[i], i, eyes, start_up[i], supports)
            n = int(fit.counts[i])
            if status == "tracked":
                self.seen[i] = n
            positions.append(Ti[:3, 3].copy())
            quats.append(matrix_to_quat(Ti[:3, :3]))
            tracked.append(TrackedObject(obj.name, status, n, float(fit.rmse[i])))
        arrangement = Arrangement(np.array(positions), np.array(quats))
        appeared = self._appeared(P, fit.poses, eyes)
        total = time.perf_counter() - t0
        phases["status"] = total - phases["points"] - phases["register"] - phases["search"]
        obs = Observation(arrangement, tracked, appeared, float(frames[-1].timestamp), total, phases)
        self.last = arrangement
        self.history.append(obs)
        return obs

    def _off(self, frames: list[Frame], fit: _Fit, i: int, eyes: np.ndarray) -> bool:
        """Whether object ``i``'s registration is lost: not seen, seen through, or sitting on another
        object's colors."""
        o = self.options
        return bool(
            fit.counts[i] < o.min_points
            or self._violation(frames, fit.poses[i], i, eyes) > o.lost_violation
            or self._color_off(self._chroma, fit.owner, i) > o.color_tolerance
        )

    def _search_again(
        self,
        frames: list[Frame],
        P: np.ndarray,
        fit: _Fit,
        T_init: list[np.ndarray],
        lost: list[int],
        weak: list[int],
        eyes: np.ndarray,
    ) -> None:
        """Search for the ``lost`` objects (from their priors ``T_init``) and relocalise the ``weak``
        ones among the points no other object explains, then register the objects found and their
        neighbours again (``fit`` updated in place)."""
        n_obj = len(self.scene.objects)
        good = [i for i in range(n_obj) if i not in lost]  # a weak registration keeps its points
        free, free_c, labels = self._free_points(P, fit.poses, good, eyes)
        found, labels = self._find_lost(frames, free, free_c, labels, fit.poses, T_init, lost, eyes)
        relocated, labels = self._relocate_weak(frames, free, free_c, labels, fit.poses, weak, eyes)
        failed = [i for i in lost if i not in found]
        if found or relocated:
            # the points are shared out again among all but the objects not found; the re-detected
            # objects and their neighbours (within 10 cm) are registered again, the others stay; a
            # relocalised object alone (its neighbours' registrations were not in doubt)
            compete = [j for j in range(n_obj) if j not in failed]
            xy = np.array([fit.poses[j][:2, 3] for j in range(n_obj)])
            near = np.zeros(n_obj, dtype=bool)
            if found:
                near = np.linalg.norm(xy[:, None] - xy[found][None], axis=2).min(axis=1) < 0.1
            near[relocated] = True
            active = [j for j in compete if near[j]]
            fit.poses, c2, r2, fit.owner = self._register(P, fit.poses, eyes, compete, active)
            for j in active:
                fit.counts[j], fit.rmse[j] = c2[j], r2[j]
            for j in failed:
                fit.counts[j] = 0

    def _free_points(
        self, P: np.ndarray, T: list[np.ndarray], good: list[int], eyes: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The points (and their chromaticities) farther than half ``appear_distance`` from the
        visible models of the ``good`` objects at poses ``T``, and their Euclidean clusters."""
        from scipy.spatial import cKDTree

        o = self.options
        C = self._chroma
        claimed = np.zeros(len(P), dtype=bool)
        if good:
            d, _ = cKDTree(np.concatenate([self._visible_model(T[i], i, eyes) for i in good])).query(
                P, distance_upper_bound=o.appear_distance / 2
            )
            claimed = np.isfinite(d)
        free, free_c = P[~claimed], C[~claimed]
        labels = euclidean_clusters(free, self.seg.cluster_eps) if len(free) else np.zeros(0, dtype=int)
        return free, free_c, labels

    def _claim(self, free: np.ndarray, labels: np.ndarray, T: np.ndarray, i: int, eyes: np.ndarray) -> np.ndarray:
        """``labels`` with the free points that object ``i``'s visible model at ``T`` explains taken
        out (-1): they are no longer free for the next object searched."""
        from scipy.spatial import cKDTree

        d, _ = cKDTree(self._visible_model(T, i, eyes)).query(
            free, distance_upper_bound=self.options.appear_distance / 2
        )
        return np.where(np.isfinite(d), -1, labels)

    def _find_lost(
        self,
        frames: list[Frame],
        free: np.ndarray,
        free_c: np.ndarray,
        labels: np.ndarray,
        T: list[np.ndarray],
        T_init: list[np.ndarray],
        lost: list[int],
        eyes: np.ndarray,
    ) -> tuple[list[int], np.ndarray]:
        """Search for each lost object from its prior; the place found replaces its pose in ``T``.
        Returns the objects found and the free points' labels without the points they took."""
        found: list[int] = []
        # near their priors first, then farther (so a look-alike's place is not taken from afar);
        # the largest objects first: a small one cannot take a big one's points
        for far_stage in (False, True):
            for i in sorted(lost, key=lambda j: -len(self.models[j][0])):
                if i in found:
                    continue
                Ts, viol, _match = self._search(frames, free, free_c, labels, T_init[i], i, eyes, far_stage)
                if viol <= self.options.lost_violation:
                    T[i] = Ts
                    found.append(i)
                    # its points are no longer free for the next lost object
                    labels = self._claim(free, labels, Ts, i, eyes)
        return found, labels

    def _relocate_weak(
        self,
        frames: list[Frame],
        free: np.ndarray,
        free_c: np.ndarray,
        labels: np.ndarray,
        T: list[np.ndarray],
        weak: list[int],
        eyes: np.ndarray,
    ) -> tuple[list[int], np.ndarray]:
        """Search for each weakly registered object from its registration, upright only; the place
        found replaces its pose in ``T`` only where the depth agrees with it better than with the
        registration. Returns the objects relocated and the labels without the points they took."""
        relocated: list[int] = []
        for i in weak:  # relocalised only where the depth agrees better than with the registration
            m_r, _, v_r = self._depth_check(frames, self._visible_model(T[i], i, eyes))
            for far_stage in (False, True):
                # upright only: a registration that merely weakened is no evidence of a fall
                Ts, viol, _ = self._search(frames, free, free_c, labels, T[i], i, eyes, far_stage, tipped=False)
                if viol > self.options.lost_violation:
                    continue
                m_s, _, v_s = self._depth_check(frames, self._visible_model(Ts, i, eyes))
                if m_s - 2 * v_s > 2 * max(m_r - 2 * v_r, 0):
                    T[i] = Ts
                    relocated.append(i)
                    labels = self._claim(free, labels, Ts, i, eyes)
                    break
        return relocated, labels

    def _status(
        self,
        frames: list[Frame],
        P: np.ndarray,
        fit: _Fit,
        T_prior: np.ndarray,
        i: int,
        eyes: np.ndarray,
        start_up: np.ndarray,
        supports: list[SupportPlane],
    ) -> tuple[np.ndarray, str]:
        """Object ``i``'s observed pose and status: not seen, the prior ``T_prior`` and why
        (``_unseen_status``); seen, "fell" when its up axis left ``start_up`` by more than
        ``fell_tilt`` (and standing explains the depth no better) or it is below its support, else
        "tracked"."""
        o = self.options
        Ti = fit.poses[i]
        if self._off(frames, fit, i, eyes):
            return T_prior, self._unseen_status(frames, T_prior, i)
        up = Ti[:3, :3] @ self._axis(i)
        if math.acos(float(np.clip(up @ start_up, -1.0, 1.0))) > o.fell_tilt:
            # a fall is a strong claim: keep it only if it explains the depth better than
            # the object standing where the registration put it
            Tu = T_prior.copy()
            Tu[:2, 3] = Ti[:2, 3]
            Tu = self._refine(P, Tu, i, eyes)
            m_f, _, v_f = self._depth_check(frames, self._visible_model(Ti, i, eyes))
            m_u, _, v_u = self._depth_check(frames, self._visible_model(Tu, i, eyes))
            if m_u - 2 * v_u >= m_f - 2 * v_f:
                Ti = Tu
                up = Ti[:3, :3] @ self._axis(i)
        below = any(sp.contains_xy(Ti[None, :2, 3])[0] and sp.signed_height(Ti[None, :3, 3])[0] < 0 for sp in supports)
        if math.acos(float(np.clip(up @ start_up, -1.0, 1.0))) > o.fell_tilt or below:
            return Ti, "fell"
        return Ti, "tracked"

    def _appeared(self, P: np.ndarray, T: list[np.ndarray], eyes: np.ndarray) -> list[Appeared]:
        """Clusters of at least ``appear_min_voxels`` points farther than ``appear_distance`` from
        every object's visible model: a new object?"""
        from scipy.spatial import cKDTree

        o = self.options
        appeared: list[Appeared] = []
        if not len(P):
            return appeared
        d, _ = cKDTree(
            np.concatenate(
                [self._visible_model(T[i], i, eyes) for i in range(len(self.scene.objects))] + [np.full((1, 3), 1e6)]
            )
        ).query(P, distance_upper_bound=o.appear_distance)
        far = P[~np.isfinite(d)]
        if len(far) >= o.appear_min_voxels:
            labels = euclidean_clusters(far, self.seg.cluster_eps)
            for c in range(labels.max() + 1):
                m = labels == c
                if m.sum() >= o.appear_min_voxels:
                    c0, c1, c2 = (float(v) for v in far[m].mean(axis=0))
                    appeared.append(Appeared((c0, c1, c2), int(m.sum())))
        return appeared

    def _axis(self, i: int) -> np.ndarray:
        """The object's up axis in its body frame (a cylinder's axis, else body z)."""
        obj = self.scene.objects[i]
        return obj.shapes[0].pose.matrix()[:3, 2] if _is_cylinder(obj) else np.array([0.0, 0.0, 1.0])
