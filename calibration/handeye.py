"""Hand-eye calibration for a fixed camera (eye-to-hand) or a wrist camera (eye-in-hand).

One model covers both set-ups. With M_i the robot motion of view i and C_i the observed
board pose T_camera_board,

    C_i = X^-1 M_i Y

eye-to-hand (camera fixed, board on the flange): X = T_base_camera,   Y = T_flange_board, M_i = T_base_flange_i
eye-in-hand (camera on the flange, board fixed): X = T_flange_camera, Y = T_base_board,   M_i = T_base_flange_i^-1

cv2.calibrateHandEye wants the motions "gripper2base" G_i with G_i X C_i constant, i.e. G_i = M_i^-1
(the flange pose itself eye-in-hand, its inverse eye-to-hand). cv2.calibrateRobotWorldHandEye solves
C_i W = Z B_i with B_i = M_i, giving W = Y^-1 and Z = X^-1. A closed-form solution is then refined by
minimising the corner reprojection error over all views, views with large residuals are dropped
and the problem re-solved.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

from calibration.errors import CalibrationError
from calibration.intrinsics import Intrinsics
from calibration.transforms import (
    from_rvec_tvec,
    invert,
    make_transform,
    mean_transform,
    rotation_angle_deg,
    to_rvec_tvec,
)
from casco_robot.errors import ConfigError

Setup = Literal["eye-to-hand", "eye-in-hand"]
SETUPS: tuple[str, ...] = ("eye-to-hand", "eye-in-hand")

HAND_EYE_METHODS = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
    "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {
    "SHAH": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    "LI": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI,
}
METHODS: tuple[str, ...] = tuple(HAND_EYE_METHODS) + tuple(ROBOT_WORLD_METHODS)


@dataclass
class HandEyeOptions:
    """How to solve hand-eye calibration.

    Fields:
        method: closed-form solver, one of METHODS (TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS
            via cv2.calibrateHandEye; SHAH, LI via cv2.calibrateRobotWorldHandEye).
        refine: refine the closed-form answer by minimising corner reprojection error.
        robot_position_sigma_mm, robot_rotation_deg: expected per-view error of the flange
            poses (forward kinematics); the refinement weighs image against robot evidence
            with them. Set both to 0 to treat the robot poses as exact.
        min_views: fewest usable views accepted (3 gives the two independent motions needed).
        min_rotation_deg: the largest relative rotation between any two flange poses must
            exceed this, and the rotation axes must not all be parallel.
        outlier_factor: a view is an outlier if its residual exceeds outlier_factor * median ...
        outlier_min_position_mm, outlier_min_rotation_deg: ... and also these floors, so that
            a set of uniformly good views is never thinned.
        outlier_max_position_mm, outlier_max_rotation_deg: a view above these is always an
            outlier, however bad the median is (so mostly-bad data cannot vote itself in).
        max_outlier_fraction: at most this fraction of the views may be dropped as outliers;
            needing more means the data is inconsistent and calibration fails.
    """

    method: str = "PARK"
    refine: bool = True
    robot_position_sigma_mm: float = 0.5
    robot_rotation_sigma_deg: float = 0.05
    min_views: int = 3
    min_rotation_deg: float = 5.0
    outlier_factor: float = 3.0
    outlier_min_position_mm: float = 3.0
    outlier_min_rotation_deg: float = 0.3
    outlier_max_position_mm: float = 10.0
    outlier_max_rotation_deg: float = 1.0
    max_outlier_fraction: float = 0.34

    def __post_init__(self) -> None:
        self.method = str(self.method).upper()
        if self.method not in METHODS:
            raise ConfigError(f"hand-eye method {self.method!r} is unknown; valid: {', '.join(METHODS)}")
        if not (
            self.outlier_min_position_mm <= self.outlier_max_position_mm
            and self.outlier_min_rotation_deg <= self.outlier_max_rotation_deg
        ):
            raise ConfigError("outlier_min_* thresholds must not exceed outlier_max_*")
        if self.robot_position_sigma_mm < 0 or self.robot_rotation_sigma_deg < 0:
            raise ConfigError("robot_position_sigma_mm and robot_rotation_sigma_deg must be >= 0")
        if self.min_views < 3:
            raise ConfigError(f"min_views must be >= 3, got {self.min_views}")


@dataclass
class HandEyeObservation:
    """One usable view: the flange pose, the board pose seen, and (for refinement) the corners.

    Fields:
        name: view name, used in reports.
        T_base_flange: 4x4 flange pose from forward kinematics.
        T_camera_board: 4x4 board pose from PnP.
        object_points, image_points: matched ChArUco corners (N,3) board frame / (N,2) pixels.
    """

    name: str
    T_base_flange: np.ndarray
    T_camera_board: np.ndarray
    object_points: np.ndarray | None = None
    image_points: np.ndarray | None = None


@dataclass
class ViewResidual:
    """How well the solution predicts one view's board pose.

    position_mm: distance between predicted and observed board centre; rotation_deg: angle
    between predicted and observed board orientation; reprojection_px: RMS corner error of the
    predicted pose (None without corners); status: 'used' or 'outlier'.
    """

    name: str
    position_mm: float
    rotation_deg: float
    reprojection_px: float | None
    status: str = "used"


@dataclass
class HandEyeResult:
    """Solution of hand-eye calibration.

    T_camera: T_base_camera (eye-to-hand) or T_flange_camera (eye-in-hand).
    T_board: T_flange_board (eye-to-hand) or T_base_board (eye-in-hand).
    residuals: one entry per observation (used and outlier views).
    dropped: (view name, reason) for each outlier view.
    """

    setup: str
    method: str
    T_camera: np.ndarray
    T_board: np.ndarray
    residuals: list[ViewResidual]
    dropped: list[tuple[str, str]] = field(default_factory=list)
    refined: bool = False

    @property
    def used(self) -> list[ViewResidual]:
        return [r for r in self.residuals if r.status == "used"]

    def summary(self) -> dict[str, Any]:
        """Residual statistics over the used views (the 'residuals' block of an extrinsics file)."""
        used = self.used
        pos = np.array([r.position_mm for r in used])
        rot = np.array([r.rotation_deg for r in used])
        out: dict[str, Any] = {
            "views_used": len(used),
            "position_mm": {
                "median": float(np.median(pos)),
                "rms": float(np.sqrt(np.mean(pos**2))),
                "max": float(pos.max()),
            },
            "rotation_deg": {
                "median": float(np.median(rot)),
                "rms": float(np.sqrt(np.mean(rot**2))),
                "max": float(rot.max()),
            },
            "per_view": [
                {
                    "name": r.name,
                    "status": r.status,
                    "position_mm": r.position_mm,
                    "rotation_deg": r.rotation_deg,
                    **({"reprojection_px": r.reprojection_px} if r.reprojection_px is not None else {}),
                }
                for r in self.residuals
            ],
            "dropped": [{"name": n, "reason": why} for n, why in self.dropped],
        }
        reproj = [r.reprojection_px for r in used if r.reprojection_px is not None]
        if reproj:
            out["reprojection_px_rms"] = float(np.sqrt(np.mean(np.square(reproj))))
        return out


def _check_setup(setup: str) -> None:
    if setup not in SETUPS:
        raise ConfigError(f"hand-eye setup {setup!r} is unknown; valid: {', '.join(SETUPS)}")


def robot_motions(setup: str, T_base_flange: Sequence[np.ndarray]) -> list[np.ndarray]:
    """M_i of the model C_i = X^-1 M_i Y (see the module docstring)."""
    _check_setup(setup)
    if setup == "eye-to-hand":
        return [np.asarray(T, dtype=float) for T in T_base_flange]
    return [invert(np.asarray(T, dtype=float)) for T in T_base_flange]


def predict_board_poses(
    setup: str, T_camera: np.ndarray, T_board: np.ndarray, T_base_flange: Sequence[np.ndarray]
) -> list[np.ndarray]:
    """Board poses in the camera frame that a solution predicts for the given flange poses."""
    X_inv = invert(T_camera)
    return [X_inv @ M @ T_board for M in robot_motions(setup, T_base_flange)]


def check_motion_diversity(names: Sequence[str], T_base_flange: Sequence[np.ndarray], min_rotation_deg: float) -> None:
    """Raise CalibrationError unless the flange orientations differ enough for hand-eye to be solvable.

    The rotation is recovered from relative motions: at least one pair must rotate by more than
    min_rotation_deg, and the rotation axes must not all be parallel (else the translation
    along that axis is unobservable).
    """
    Rs = [np.asarray(T, dtype=float)[:3, :3] for T in T_base_flange]
    axes, best = [], 0.0
    for i in range(len(Rs)):
        for j in range(i + 1, len(Rs)):
            R_rel = Rs[j] @ Rs[i].T  # axis in the base frame, common to all pairs
            angle = rotation_angle_deg(Rs[i], Rs[j])
            best = max(best, angle)
            if angle > min_rotation_deg:
                rvec, _ = cv2.Rodrigues(R_rel)
                axes.append(rvec.ravel() / np.linalg.norm(rvec))
    if best <= min_rotation_deg:
        raise CalibrationError(
            f"degenerate views: the flange orientations differ by at most {best:.2f} deg "
            f"(need > {min_rotation_deg} deg between some pair) over views {', '.join(names)}; "
            "capture poses with different orientations"
        )
    sv = np.linalg.svd(np.asarray(axes), compute_uv=False)
    if len(sv) < 2 or sv[1] / sv[0] < np.sin(np.radians(min_rotation_deg)):
        raise CalibrationError(
            "degenerate views: all relative rotations are about (nearly) the same axis; "
            "rotate the flange about at least two different axes"
        )


def solve_closed_form(
    setup: str, method: str, T_base_flange: Sequence[np.ndarray], T_camera_board: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) by one of OpenCV's closed-form methods; X = camera transform, Y = board transform."""
    _check_setup(setup)
    method = method.upper()
    M = robot_motions(setup, T_base_flange)
    C = [np.asarray(T, dtype=float) for T in T_camera_board]
    if method in HAND_EYE_METHODS:
        G = [invert(m) for m in M]
        R, t = cv2.calibrateHandEye(
            [g[:3, :3] for g in G],
            [g[:3, 3].reshape(3, 1) for g in G],
            [c[:3, :3] for c in C],
            [c[:3, 3].reshape(3, 1) for c in C],
            method=HAND_EYE_METHODS[method],
        )
        X = make_transform(R, t)
        Y = mean_transform([invert(m) @ X @ c for m, c in zip(M, C)])
    elif method in ROBOT_WORLD_METHODS:
        R_w, t_w, R_z, t_z = cv2.calibrateRobotWorldHandEye(
            [c[:3, :3] for c in C],
            [c[:3, 3].reshape(3, 1) for c in C],
            [m[:3, :3] for m in M],
            [m[:3, 3].reshape(3, 1) for m in M],
            method=ROBOT_WORLD_METHODS[method],
        )
        X = invert(make_transform(R_z, t_z))
        Y = invert(make_transform(R_w, t_w))
    else:
        raise ConfigError(f"hand-eye method {method!r} is unknown; valid: {', '.join(METHODS)}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise CalibrationError(f"hand-eye method {method} returned a non-finite solution")
    return X, Y


def refine_reprojection(
    setup: str,
    X: np.ndarray,
    Y: np.ndarray,
    observations: Sequence[HandEyeObservation],
    intrinsics: Intrinsics,
    *,
    robot_sigma: tuple[float, float] | None = (0.5e-3, np.radians(0.05)),
) -> tuple[np.ndarray, np.ndarray]:
    """Jointly refine X and Y by minimising the reprojection error of every corner in every view.

    robot_sigma = (metres, radians): the flange poses are not exact (forward kinematics, joint
    readings), so each view gets a small flange-frame correction with a Gaussian prior of that
    size, and the pixel error is weighted by the noise the PnP fits show. This is the maximum
    likelihood estimate under both noise sources; treating the robot as exact (None) lets
    robot error leak into the weakly observed depth direction.
    """
    F = [np.asarray(o.T_base_flange, dtype=float) for o in observations]
    K, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
    obj = [np.asarray(o.object_points, dtype=np.float64) for o in observations]
    img = [np.asarray(o.image_points, dtype=np.float64) for o in observations]
    n = len(observations)
    with_robot = robot_sigma is not None

    # Pixel noise from the single-view PnP fits (corrected for the 6 fitted parameters).
    sq, dof = 0.0, 0
    for o, i, C in zip(obj, img, (o.T_camera_board for o in observations)):
        rvec, tvec = to_rvec_tvec(C)
        proj, _ = cv2.projectPoints(o, rvec, tvec, K, dist)
        sq += float(np.sum((proj.reshape(-1, 2) - i) ** 2))
        dof += max(2 * len(o) - 6, 1)
    sigma_px = max(np.sqrt(sq / dof), 0.05)

    # Perturbations local to the initial solution keep the problem well scaled (a rotation about
    # the base origin would swing a camera 1 m away through large translations).
    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X @ from_rvec_tvec(p[0:3], p[3:6]), Y @ from_rvec_tvec(p[6:9], p[9:12])

    def view_residual(k: int, X_inv: np.ndarray, Yp: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        Fk = F[k] if d is None else F[k] @ from_rvec_tvec(d[:3], d[3:])
        m = Fk if setup == "eye-to-hand" else invert(Fk)
        rvec, tvec = to_rvec_tvec(X_inv @ m @ Yp)
        proj, _ = cv2.projectPoints(obj[k], rvec, tvec, K, dist)
        return (proj.reshape(-1, 2) - img[k]).ravel() / sigma_px

    prior_scale = None if robot_sigma is None else np.array([1 / robot_sigma[1]] * 3 + [1 / robot_sigma[0]] * 3)

    def correction(p: np.ndarray, k: int) -> np.ndarray:
        return p[12 + 6 * k : 18 + 6 * k]

    def deltas(p: np.ndarray) -> list[np.ndarray | None]:
        return [correction(p, k) for k in range(n)] if with_robot else [None] * n

    def residual(p: np.ndarray) -> np.ndarray:
        Xp, Yp = unpack(p)
        X_inv = invert(Xp)
        out = [view_residual(k, X_inv, Yp, d) for k, d in enumerate(deltas(p))]
        if prior_scale is not None:  # with_robot
            out.append((p[12:].reshape(n, 6) * prior_scale).ravel())
        return np.concatenate(out)

    rows = np.cumsum([0] + [2 * len(o) for o in obj])
    n_img = int(rows[-1])

    def jacobian(p: np.ndarray) -> np.ndarray:
        # Forward differences, block-sparse: view k depends on X, Y and its own correction only.
        h = 1e-7
        r0 = residual(p)
        J = np.zeros((len(r0), len(p)))
        for j in range(12):
            q = p.copy()
            q[j] += h
            J[:, j] = (residual(q) - r0) / h
        if prior_scale is not None:  # with_robot
            Xp, Yp = unpack(p)
            X_inv = invert(Xp)
            for k in range(n):
                for j in range(6):
                    dq = correction(p, k).copy()
                    dq[j] += h
                    J[rows[k] : rows[k + 1], 12 + 6 * k + j] = (
                        view_residual(k, X_inv, Yp, dq) - r0[rows[k] : rows[k + 1]]
                    ) / h
            J[n_img:, 12:] = np.diag(np.tile(prior_scale, n))
        return J

    p0 = np.zeros(12 + (6 * n if with_robot else 0))
    sol = least_squares(residual, p0, jac=jacobian, method="lm", x_scale="jac")
    return unpack(sol.x)


def view_residuals(
    setup: str,
    X: np.ndarray,
    Y: np.ndarray,
    observations: Sequence[HandEyeObservation],
    board_center: np.ndarray,
    intrinsics: Intrinsics | None,
) -> list[ViewResidual]:
    """Predicted-vs-observed board pose error for each observation."""
    preds = predict_board_poses(setup, X, Y, [o.T_base_flange for o in observations])
    out = []
    for o, P in zip(observations, preds):
        C = o.T_camera_board
        dpos = np.linalg.norm((P[:3, :3] @ board_center + P[:3, 3]) - (C[:3, :3] @ board_center + C[:3, 3]))
        reproj = None
        if intrinsics is not None and o.object_points is not None and o.image_points is not None:
            rvec, tvec = to_rvec_tvec(P)
            proj, _ = cv2.projectPoints(
                np.asarray(o.object_points, float), rvec, tvec, intrinsics.camera_matrix, intrinsics.dist_coeffs
            )
            reproj = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - o.image_points) ** 2, axis=1))))
        out.append(ViewResidual(o.name, float(dpos * 1000.0), rotation_angle_deg(P[:3, :3], C[:3, :3]), reproj))
    return out


def calibrate_hand_eye(
    observations: Sequence[HandEyeObservation],
    setup: str,
    *,
    options: HandEyeOptions | None = None,
    intrinsics: Intrinsics | None = None,
    board_center: np.ndarray | None = None,
) -> HandEyeResult:
    """Solve hand-eye calibration robustly: solve, score views, drop the worst outlier, re-solve.

    intrinsics are needed for the reprojection refinement (options.refine) and reprojection
    residuals; board_center (board frame) is where position residuals are measured (default origin).
    Raises CalibrationError for too few views, degenerate motions, or too many outliers.
    """
    _check_setup(setup)
    opts = options or HandEyeOptions()
    center = np.zeros(3) if board_center is None else np.asarray(board_center, dtype=float)
    active = list(observations)
    names = [o.name for o in active]
    if len(set(names)) != len(names):
        raise CalibrationError(f"view names must be unique, got {names}")
    if len(active) < opts.min_views:
        raise CalibrationError(
            f"hand-eye needs at least {opts.min_views} usable views, got {len(active)}"
            + (f" ({', '.join(names)})" if names else "")
        )
    can_refine = (
        opts.refine
        and intrinsics is not None
        and all(o.object_points is not None and o.image_points is not None for o in active)
    )
    robot_sigma = None
    if opts.robot_position_sigma_mm > 0 and opts.robot_rotation_sigma_deg > 0:
        robot_sigma = (opts.robot_position_sigma_mm / 1000.0, float(np.radians(opts.robot_rotation_sigma_deg)))
    max_dropped = int(np.floor(opts.max_outlier_fraction * len(active)))
    dropped: list[tuple[str, str]] = []
    outliers: list[HandEyeObservation] = []
    while True:
        check_motion_diversity([o.name for o in active], [o.T_base_flange for o in active], opts.min_rotation_deg)
        X, Y = solve_closed_form(
            setup, opts.method, [o.T_base_flange for o in active], [o.T_camera_board for o in active]
        )
        if can_refine and intrinsics is not None:
            X, Y = refine_reprojection(setup, X, Y, active, intrinsics, robot_sigma=robot_sigma)
        res = view_residuals(setup, X, Y, active, center, intrinsics)
        pos = np.array([r.position_mm for r in res])
        rot = np.array([r.rotation_deg for r in res])
        thr_pos = float(
            np.clip(opts.outlier_factor * np.median(pos), opts.outlier_min_position_mm, opts.outlier_max_position_mm)
        )
        thr_rot = float(
            np.clip(opts.outlier_factor * np.median(rot), opts.outlier_min_rotation_deg, opts.outlier_max_rotation_deg)
        )
        score = np.maximum(pos / thr_pos, rot / thr_rot)
        worst = int(np.argmax(score))
        if score[worst] <= 1.0:
            break
        r = res[worst]
        if len(dropped) + 1 > max_dropped or len(active) - 1 < opts.min_views:
            bad = [
                f"{x.name} ({x.position_mm:.1f} mm, {x.rotation_deg:.2f} deg)" for x, s in zip(res, score) if s > 1.0
            ]
            raise CalibrationError(
                "hand-eye residuals stay inconsistent after dropping "
                f"{len(dropped)} view(s) ({', '.join(n for n, _ in dropped) or 'none'}); "
                f"views above threshold {thr_pos:.1f} mm / {thr_rot:.2f} deg: {', '.join(bad)}"
            )
        dropped.append(
            (
                r.name,
                f"outlier: residual {r.position_mm:.1f} mm / {r.rotation_deg:.2f} deg "
                f"above {thr_pos:.1f} mm / {thr_rot:.2f} deg",
            )
        )
        outliers.append(active.pop(worst))
    out_res = view_residuals(setup, X, Y, outliers, center, intrinsics)
    for r in out_res:
        r.status = "outlier"
    return HandEyeResult(setup, opts.method, X, Y, res + out_res, dropped, can_refine)
