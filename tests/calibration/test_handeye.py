"""Hand-eye calibration on synthetic rendered views with known truth, for both set-ups and every method."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.calibrate import calibrate_views
from calibration.errors import CalibrationError
from calibration.handeye import (
    METHODS,
    SETUPS,
    HandEyeObservation,
    HandEyeOptions,
    calibrate_hand_eye,
    solve_closed_form,
)
from calibration.synthetic import BoardRenderer, RenderOptions, SyntheticRig, look_at_board_poses, synthetic_views
from calibration.transforms import invert, make_transform, rotation_angle_deg
from calibration.views import CapturedView
from casco_robot.errors import CascoError, ConfigError

POS_TOL_MM = 2.0
ROT_TOL_DEG = 0.2
RENDER = RenderOptions(noise_sigma=3.0, blur_sigma=0.8, occlusion=0.06)


def errors(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    return (
        float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]) * 1000.0),
        rotation_angle_deg(T[:3, :3], T_true[:3, :3]),
    )


@pytest.fixture(scope="module", params=SETUPS)
def scenario(request):
    """18 rendered views (noise, blur, some partially occluded) and 3 garbage frames, detected once."""
    rig = SyntheticRig.default(request.param)
    views = synthetic_views(rig, 18, np.random.default_rng(11), n_garbage=3, render=RENDER, occluded_fraction=0.35)
    detected = calibrate_views(views, rig.setup, board=rig.spec, intrinsics=rig.intrinsics)
    return rig, views, detected


@pytest.mark.parametrize("refine", [True, False], ids=["refined", "closed-form"])
@pytest.mark.parametrize("method", METHODS)
def test_recovers_truth_with_garbage_views(scenario, method, refine):
    rig, views, detected = scenario
    result = detected.resolve(HandEyeOptions(method=method, refine=refine))
    dpos, drot = errors(result.T_camera, rig.T_camera)
    assert dpos < POS_TOL_MM and drot < ROT_TOL_DEG, (dpos, drot)
    # The board transform solved alongside is also right.
    bpos, brot = errors(result.hand_eye.T_board, rig.T_board)
    assert bpos < POS_TOL_MM and brot < ROT_TOL_DEG, (bpos, brot)
    assert len(result.hand_eye.used) >= 15
    garbage = {v.name for v in views if v.name.startswith("garbage")}
    assert garbage <= set(result.bad_views)
    report = result.report()
    for name in garbage:
        assert f"{name}" in report and "no usable board" in report
    assert set(result.bad_views).isdisjoint(r.name for r in result.hand_eye.used)


def test_closed_form_math_is_exact_on_noise_free_poses():
    """The set-up-dependent inversions of robot poses are right: exact data gives the exact answer."""
    rng = np.random.default_rng(2)
    for setup in SETUPS:
        rig = SyntheticRig.default(setup)
        C = look_at_board_poses(rig.spec, 8, rng)
        F = [rig.flange_pose(c) for c in C]
        for method in METHODS:
            X, Y = solve_closed_form(setup, method, F, C)
            assert errors(X, rig.T_camera)[0] < 1e-3 and errors(X, rig.T_camera)[1] < 1e-4, (setup, method)
            assert errors(Y, rig.T_board)[0] < 1e-3, (setup, method)


def test_wrong_robot_pose_is_dropped_as_outlier(scenario):
    rig, views, _ = scenario
    bad = [CapturedView(v.name, v.image, v.T_base_flange.copy()) for v in views]
    target = next(v for v in bad if v.name == "view_004")
    # A flange pose 25 mm and 1.5 deg off (e.g. a stale joint reading).
    R_err = make_transform(cv2.Rodrigues(np.array([0.0, np.radians(1.5), 0.0]))[0], [0.025, 0, 0])
    target.T_base_flange = target.T_base_flange @ R_err
    result = calibrate_views(bad, rig.setup, board=rig.spec, intrinsics=rig.intrinsics)
    assert "view_004" in [n for n, _ in result.hand_eye.dropped]
    assert "view_004" in result.report() and "outlier" in result.report()
    dpos, drot = errors(result.T_camera, rig.T_camera)
    assert dpos < POS_TOL_MM and drot < ROT_TOL_DEG


def _render_at_flange_poses(rig: SyntheticRig, flange_poses, seed=0):
    rng = np.random.default_rng(seed)
    renderer = BoardRenderer(rig.spec, rig.intrinsics, RenderOptions(noise_sigma=2.0))
    return [CapturedView(f"v{i}", renderer.render(rig.camera_board(T), rng), T) for i, T in enumerate(flange_poses)]


@pytest.mark.parametrize("setup", SETUPS)
def test_same_orientation_views_are_degenerate(setup):
    rig = SyntheticRig.default(setup)
    C0 = look_at_board_poses(rig.spec, 1, np.random.default_rng(7))[0]
    F0 = rig.flange_pose(C0)
    # Translate the flange only: every view has the same orientation.
    flange = [F0 @ make_transform(np.eye(3), d) for d in np.random.default_rng(8).uniform(-0.04, 0.04, (8, 3))]
    views = _render_at_flange_poses(rig, flange)
    with pytest.raises(
        CalibrationError, match=r"degenerate views: the flange orientations differ by at most 0\.00 deg"
    ):
        calibrate_views(views, setup, board=rig.spec, intrinsics=rig.intrinsics)


def test_rotations_about_one_axis_are_degenerate():
    rig = SyntheticRig.default("eye-in-hand")
    C0 = look_at_board_poses(rig.spec, 1, np.random.default_rng(7), max_tilt_deg=9.0)[0]
    F0 = rig.flange_pose(C0)
    flange = [
        F0 @ make_transform(cv2.Rodrigues(np.array([0.0, 0.0, a]))[0], [0, 0, 0])
        for a in np.radians([-20, -10, 0, 10, 20])
    ]
    obs = [HandEyeObservation(f"v{i}", F, rig.camera_board(F)) for i, F in enumerate(flange)]
    with pytest.raises(CalibrationError, match="same axis"):
        calibrate_hand_eye(obs, "eye-in-hand")


@pytest.mark.parametrize("setup", SETUPS)
def test_fewer_than_three_views_is_an_error(setup):
    rig = SyntheticRig.default(setup)
    good = synthetic_views(rig, 2, np.random.default_rng(9), n_garbage=2, render=RenderOptions(), occluded_fraction=0.0)
    with pytest.raises(CalibrationError, match=r"only 2 usable view\(s\), need at least 3") as exc:
        calibrate_views(good, setup, board=rig.spec, intrinsics=rig.intrinsics)
    assert "garbage_0" in str(exc.value) and "garbage_1" in str(exc.value)
    with pytest.raises(CalibrationError, match="at least 3 usable views, got 0"):
        calibrate_hand_eye([], setup)


def test_inconsistent_data_raises_instead_of_answering():
    """Board poses that no single camera transform explains: too many outliers is an error."""
    rig = SyntheticRig.default("eye-to-hand")
    rng = np.random.default_rng(10)
    C = look_at_board_poses(rig.spec, 9, rng)
    other = SyntheticRig.default("eye-in-hand")
    flange = [rig.flange_pose(c) if i % 2 else other.flange_pose(c) for i, c in enumerate(C)]
    obs = [HandEyeObservation(f"v{i}", F, c) for i, (F, c) in enumerate(zip(flange, C))]
    with pytest.raises(CalibrationError, match="inconsistent") as exc:
        calibrate_hand_eye(obs, "eye-to-hand", options=HandEyeOptions(refine=False))
    print(exc.value)


def test_bad_options_name_valid_values():
    with pytest.raises(ConfigError, match="TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS, SHAH, LI"):
        HandEyeOptions(method="magic")
    with pytest.raises(CascoError, match="eye-to-hand, eye-in-hand"):
        calibrate_hand_eye([], "hand-in-eye")
    assert HandEyeOptions(method="tsai").method == "TSAI"
    T = make_transform(np.eye(3), [1, 2, 3])
    assert np.allclose(invert(T) @ T, np.eye(4))


def test_refinement_with_exact_robot_model(scenario):
    """Robot poses treated as exact (no per-view correction) is the other refinement mode."""
    rig, _, detected = scenario
    result = detected.resolve(HandEyeOptions(robot_position_sigma_mm=0.0, robot_rotation_sigma_deg=0.0))
    assert result.hand_eye.refined
    dpos, drot = errors(result.T_camera, rig.T_camera)
    assert dpos < POS_TOL_MM and drot < ROT_TOL_DEG


def test_residuals_are_reported_per_view(scenario):
    rig, views, detected = scenario
    s = detected.summary()
    names = {r["name"] for r in s["per_view"]}
    assert names == {r.name for r in detected.hand_eye.residuals}
    assert all(r["position_mm"] < 1.0 and r["rotation_deg"] < 0.2 for r in s["per_view"] if r["status"] == "used")
    assert s["views_used"] == len(detected.hand_eye.used)
    assert {r["name"] for r in s["rejected"]} >= {v.name for v in views if v.name.startswith("garbage")}
