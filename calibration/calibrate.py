"""From captured views to a calibrated camera: detect, (calibrate intrinsics,) solve hand-eye, report."""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from calibration.board import BoardDetection, BoardDetector, CharucoBoardSpec
from calibration.errors import CalibrationError
from calibration.extrinsics import Extrinsics
from calibration.handeye import HandEyeObservation, HandEyeOptions, HandEyeResult, calibrate_hand_eye
from calibration.intrinsics import Intrinsics, calibrate_intrinsics
from calibration.views import CapturedView


@dataclass
class CalibrationOptions:
    """Options of the whole calibration.

    Fields:
        min_corners: a view needs at least this many ChArUco corners to be used.
        max_pnp_rms_px: a view whose own board pose reprojects worse than this is rejected
            (a wrong detection or a blurred frame).
        distortion_model: when intrinsics are calibrated: 'none', 'k1k2' or 'k1k2p1p2k3'.
        hand_eye: the hand-eye solver options (method, outlier rule, degeneracy thresholds).
    """

    min_corners: int = 8
    max_pnp_rms_px: float = 2.0
    distortion_model: str = "k1k2p1p2k3"
    hand_eye: HandEyeOptions = field(default_factory=HandEyeOptions)


@dataclass
class CalibrationResult:
    """Everything a calibration run found.

    rejected: (view name, reason) for views not used at all (no board, too few corners, bad PnP).
    observations: the detected views handed to hand-eye (kept so `resolve` can try another method).
    hand_eye.dropped: views used for detection but dropped as hand-eye outliers.
    intrinsics_rms_px: reprojection RMS of intrinsics calibration, None if intrinsics were given.
    """

    setup: str
    board: CharucoBoardSpec
    intrinsics: Intrinsics
    hand_eye: HandEyeResult
    rejected: list[tuple[str, str]]
    intrinsics_rms_px: float | None = None
    observations: list[HandEyeObservation] = field(default_factory=list, repr=False)
    created: str = field(default_factory=lambda: dt.datetime.now(dt.UTC).isoformat(timespec="seconds"))

    @property
    def T_camera(self) -> np.ndarray:
        """T_base_camera (eye-to-hand) or T_flange_camera (eye-in-hand)."""
        return self.hand_eye.T_camera

    @property
    def bad_views(self) -> list[str]:
        """Names of every view not in the final solution (rejected or dropped as outliers)."""
        return [n for n, _ in self.rejected] + [n for n, _ in self.hand_eye.dropped]

    def summary(self) -> dict:
        s = self.hand_eye.summary()
        s["rejected"] = [{"name": n, "reason": why} for n, why in self.rejected]
        if self.intrinsics_rms_px is not None:
            s["intrinsics_rms_px"] = self.intrinsics_rms_px
        return s

    def to_extrinsics(self) -> Extrinsics:
        return Extrinsics(
            self.setup,
            self.T_camera.copy(),
            self.intrinsics,
            self.hand_eye.method,
            self.summary(),
            self.created,
            self.hand_eye.T_board.copy(),
            self.board,
        )

    def resolve(self, options: HandEyeOptions) -> CalibrationResult:
        """The same detections solved again with other hand-eye options (e.g. another method)."""
        he = calibrate_hand_eye(
            self.observations, self.setup, options=options, intrinsics=self.intrinsics, board_center=self.board.center
        )
        return CalibrationResult(
            self.setup, self.board, self.intrinsics, he, list(self.rejected), self.intrinsics_rms_px, self.observations
        )

    def report(self) -> str:
        """Human-readable report: solution, residuals per view, and every view left out and why."""
        he = self.hand_eye
        key = "T_base_camera" if self.setup == "eye-to-hand" else "T_flange_camera"
        s = he.summary()
        lines = [
            f"hand-eye calibration ({self.setup}, method {he.method}{', reprojection-refined' if he.refined else ''})",
            f"{key} =",
            *("  " + " ".join(f"{v:+.5f}" for v in row) for row in self.T_camera),
            f"views used: {s['views_used']}; residual position median {s['position_mm']['median']:.2f} mm "
            f"max {s['position_mm']['max']:.2f} mm; rotation median {s['rotation_deg']['median']:.3f} deg "
            f"max {s['rotation_deg']['max']:.3f} deg",
        ]
        if self.intrinsics_rms_px is not None:
            lines.append(f"intrinsics calibrated from the views: RMS {self.intrinsics_rms_px:.3f} px")
        lines.append("per view:")
        for r in he.residuals:
            rp = f" reproj {r.reprojection_px:.2f} px" if r.reprojection_px is not None else ""
            lines.append(f"  {r.name:<16} {r.status:<8} {r.position_mm:7.2f} mm {r.rotation_deg:7.3f} deg{rp}")
        for n, why in self.rejected:
            lines.append(f"  {n:<16} rejected {why}")
        for n, why in he.dropped:
            lines.append(f"  {n:<16} dropped  {why}")
        return "\n".join(lines)


def calibrate_views(
    views: Sequence[CapturedView],
    setup: str,
    *,
    board: CharucoBoardSpec | None = None,
    intrinsics: Intrinsics | None = None,
    options: CalibrationOptions | None = None,
) -> CalibrationResult:
    """Calibrate a camera against the robot from captured views.

    Views without a usable board are rejected and named; intrinsics are calibrated from the
    usable views if not given; then robust hand-eye calibration (see calibrate_hand_eye).
    Raises CalibrationError if fewer than the minimum number of views remain or the motions are degenerate.
    """
    board = board or CharucoBoardSpec()
    opts = options or CalibrationOptions()
    detector = BoardDetector(board, min_corners=opts.min_corners)
    rejected: list[tuple[str, str]] = []
    detections: list[tuple[CapturedView, BoardDetection]] = []
    for v in views:
        det = detector.detect(v.image)
        why = detector.usable(det)
        if why is None:
            detections.append((v, det))
        else:
            rejected.append((v.name, f"no usable board: {why}"))
    intrinsics_rms = None
    if intrinsics is None:
        sizes = {(v.image.shape[1], v.image.shape[0]) for v, _ in detections}
        if len(sizes) > 1:
            raise CalibrationError(f"views have different image sizes {sorted(sizes)}; cannot calibrate intrinsics")
        if len(detections) < 3:
            raise CalibrationError(_too_few(len(detections), rejected, "calibrate intrinsics"))
        cal = calibrate_intrinsics(
            [d.object_points for _, d in detections],
            [d.image_points for _, d in detections],
            sizes.pop(),
            distortion_model=opts.distortion_model,
        )
        intrinsics, intrinsics_rms = cal.intrinsics, cal.rms_px
    observations = []
    for v, det in detections:
        if (v.image.shape[1], v.image.shape[0]) != intrinsics.size:
            rejected.append(
                (
                    v.name,
                    f"image size {v.image.shape[1]}x{v.image.shape[0]} != intrinsics {intrinsics.width}x{intrinsics.height}",
                )
            )
            continue
        pose = detector.estimate_pose(det, intrinsics)
        if pose.rms_px > opts.max_pnp_rms_px:
            rejected.append((v.name, f"board pose reprojects at {pose.rms_px:.2f} px > {opts.max_pnp_rms_px} px"))
            continue
        observations.append(
            HandEyeObservation(
                v.name, np.asarray(v.T_base_flange, float), pose.T_camera_board, det.object_points, det.image_points
            )
        )
    if len(observations) < opts.hand_eye.min_views:
        raise CalibrationError(_too_few(len(observations), rejected, "solve hand-eye", opts.hand_eye.min_views))
    result = calibrate_hand_eye(
        observations, setup, options=opts.hand_eye, intrinsics=intrinsics, board_center=board.center
    )
    return CalibrationResult(setup, board, intrinsics, result, rejected, intrinsics_rms, observations)


def _too_few(n: int, rejected: list[tuple[str, str]], what: str, need: int = 3) -> str:
    msg = f"only {n} usable view(s), need at least {need} to {what}"
    if rejected:
        msg += "; rejected: " + "; ".join(f"{name}: {why}" for name, why in rejected)
    return msg
