"""ChArUco board spec, detection, board pose and intrinsics."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.board import BoardDetector, CharucoBoardSpec
from calibration.errors import CalibrationError
from calibration.intrinsics import Intrinsics, calibrate_intrinsics
from calibration.synthetic import BoardRenderer, RenderOptions, SyntheticRig, look_at_board_poses, noise_image
from calibration.transforms import rotation_angle_deg
from casco_robot.errors import CascoError, ConfigError

INTR = Intrinsics(1280, 720, 920.0, 918.0, 641.3, 358.2)


def test_default_board_is_documented_size():
    spec = CharucoBoardSpec()
    assert (spec.squares_x, spec.squares_y, spec.dictionary) == (7, 5, "DICT_5X5_100")
    assert spec.size == pytest.approx((0.28, 0.20))
    assert spec.corner_count == 24
    assert CharucoBoardSpec.from_dict(spec.to_dict()) == spec


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"marker_length": 0.05}, "marker_length"),
        ({"square_length": -0.01}, "square_length"),
        ({"squares_x": 1}, "squares_x"),
        ({"dictionary": "DICT_9X9_1"}, "dictionary"),
        ({"squares_x": 20, "squares_y": 20, "dictionary": "DICT_4X4_50"}, "dictionary"),
    ],
)
def test_bad_board_spec_names_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        CharucoBoardSpec(**kwargs)


def test_detect_and_pose_matches_rendered_truth():
    spec = CharucoBoardSpec()
    rng = np.random.default_rng(3)
    renderer = BoardRenderer(spec, INTR, RenderOptions(noise_sigma=3.0, blur_sigma=0.8))
    det = BoardDetector(spec)
    for C in look_at_board_poses(spec, 4, rng):
        d = det.detect(renderer.render(C, rng))
        assert d.count == spec.corner_count
        pose = det.estimate_pose(d, INTR)
        assert pose.rms_px < 0.3
        P = pose.T_camera_board
        centre_err = np.linalg.norm((P[:3, :3] - C[:3, :3]) @ spec.center + P[:3, 3] - C[:3, 3])
        assert centre_err < 0.5e-3
        assert rotation_angle_deg(P[:3, :3], C[:3, :3]) < 0.1


def test_noise_image_has_no_board():
    spec = CharucoBoardSpec()
    det = BoardDetector(spec)
    d = det.detect(noise_image(INTR, np.random.default_rng(0)))
    assert d.count == 0
    with pytest.raises(CalibrationError, match="0 ChArUco corners, need at least 8"):
        det.estimate_pose(d, INTR)


def test_min_corners_is_configurable():
    spec = CharucoBoardSpec()
    rng = np.random.default_rng(4)
    img = BoardRenderer(spec, INTR).render(look_at_board_poses(spec, 1, rng)[0], rng)
    strict = BoardDetector(spec, min_corners=30)
    d = strict.detect(img)
    assert d.count == 24
    assert "need at least 30" in strict.usable(d)
    assert BoardDetector(spec, min_corners=24).usable(d) is None
    with pytest.raises(ConfigError):
        BoardDetector(spec, min_corners=3)


def test_collinear_corners_rejected():
    spec = CharucoBoardSpec()
    rng = np.random.default_rng(5)
    det = BoardDetector(spec, min_corners=4)
    d = det.detect(BoardRenderer(spec, INTR).render(look_at_board_poses(spec, 1, rng)[0], rng))
    row = d.object_points[:, 1] == d.object_points[0, 1]
    from calibration.board import BoardDetection

    one_row = BoardDetection(d.ids[row], d.image_points[row], d.object_points[row], d.markers)
    assert one_row.count >= 4
    assert "collinear" in det.usable(one_row)


def test_intrinsics_from_metadata_variants():
    ours = Intrinsics.from_metadata(INTR.to_dict())
    assert ours == INTR
    rs = Intrinsics.from_metadata(
        {"width": 1280, "height": 720, "fx": 920.0, "fy": 918.0, "ppx": 641.3, "ppy": 358.2, "coeffs": [0, 0, 0, 0, 0]}
    )
    assert rs == INTR and rs.distortion == ()
    o3d = Intrinsics.from_metadata(
        {"width": 1280, "height": 720, "intrinsic_matrix": [920.0, 0, 0, 0, 918.0, 0, 641.3, 358.2, 1]}
    )
    assert o3d == INTR
    with pytest.raises(CascoError, match="fx"):
        Intrinsics.from_metadata({"width": 1280, "height": 720, "fy": 1.0, "cx": 1.0, "cy": 1.0})
    with pytest.raises(CalibrationError, match="'fx'"):
        Intrinsics(1280, 720, -1.0, 918.0, 640.0, 360.0)
    with pytest.raises(CalibrationError, match="distortion"):
        Intrinsics(1280, 720, 900.0, 900.0, 640.0, 360.0, (0.1, 0.2, 0.3))


def test_calibrate_intrinsics_recovers_camera():
    rig = SyntheticRig.default("eye-to-hand", intrinsics=INTR)
    rng = np.random.default_rng(6)
    renderer = BoardRenderer(rig.spec, INTR, RenderOptions(noise_sigma=2.0, blur_sigma=0.7))
    det = BoardDetector(rig.spec)
    obj, img = [], []
    for C in look_at_board_poses(rig.spec, 14, rng, max_tilt_deg=45.0, max_offset=0.15):
        d = det.detect(renderer.render(C, rng))
        if det.usable(d) is None:
            obj.append(d.object_points)
            img.append(d.image_points)
    cal = calibrate_intrinsics(obj, img, INTR.size, distortion_model="k1k2")
    K = cal.intrinsics
    assert cal.rms_px < 0.3
    assert K.fx == pytest.approx(INTR.fx, rel=0.005) and K.fy == pytest.approx(INTR.fy, rel=0.005)
    assert abs(K.cx - INTR.cx) < 3.0 and abs(K.cy - INTR.cy) < 3.0
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_intrinsics(obj[:2], img[:2], INTR.size)
