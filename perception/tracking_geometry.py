"""The geometry the object tracker (:mod:`perception.tracking`) registers with: an object's model
(area-uniform points with outward normals on its convex parts, in the body frame) and the poses
and rotations it composes, among them the despin that takes a cylinder's unobservable spin about
its own axis from the prior pose.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from casco_robot.geometry import quat_to_matrix
from casco_robot.scene import MovableObject


def _surface_samples(obj: MovableObject, spacing: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals on the object's convex parts, in the body frame (area-uniform)."""
    from perception.simcamera import shape_mesh

    pts, nrm = [], []
    for s in obj.shapes:
        v, f = shape_mesh(s)
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        n = max(int(area.sum() / spacing**2), 50)
        k = rng.choice(len(f), size=n, p=area / area.sum())
        a, b = rng.random((2, n))
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        t = tri[k]
        pts.append(t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0]))
        fn = cross[k] / np.maximum(np.linalg.norm(cross[k], axis=1, keepdims=True), 1e-12)
        # faces of a convex part point away from its center
        c = v.mean(axis=0)
        fn[np.einsum("ij,ij->i", fn, pts[-1] - c) < 0] *= -1
        nrm.append(fn)
    return np.concatenate(pts), np.concatenate(nrm)


def _is_cylinder(obj: MovableObject) -> bool:
    return len(obj.shapes) == 1 and obj.shapes[0].kind == "cylinder"


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def _pose_T(position: npt.ArrayLike, quaternion: npt.ArrayLike) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix(np.asarray(quaternion)), position
    return T


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _despin(R_new: np.ndarray, R_prior: np.ndarray, axis_body: np.ndarray) -> np.ndarray:
    """R_new with the spin about the body axis taken from R_prior: the minimal rotation that
    carries the prior axis onto the new axis, applied to R_prior."""
    a, b = R_prior @ axis_body, R_new @ axis_body
    v, c = np.cross(a, b), float(np.clip(a @ b, -1.0, 1.0))
    s = np.linalg.norm(v)
    if s < 1e-12:
        return R_prior if c > 0 else R_new
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    ang = math.atan2(s, c)
    return (np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K) @ R_prior
