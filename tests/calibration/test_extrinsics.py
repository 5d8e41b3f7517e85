"""Extrinsics file: round trip, both transform encodings, atomic write, malformed files named by field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.board import CharucoBoardSpec
from calibration.errors import CalibrationError, CalibrationFormatError
from calibration.extrinsics import Extrinsics, load_extrinsics, save_extrinsics
from calibration.intrinsics import Intrinsics
from calibration.transforms import make_transform
from casco_robot.errors import CascoError
from casco_robot.geometry import matrix_to_quat

INTR = Intrinsics(1280, 720, 920.0, 918.0, 641.3, 358.2, (0.01, -0.02, 0.0, 0.0, 0.001))


def _T(angle=0.3, t=(1.3, 0.1, 0.7)):
    import cv2

    return make_transform(cv2.Rodrigues(np.array([0.1, -0.2, angle]))[0], t)


def _extrinsics(setup="eye-to-hand") -> Extrinsics:
    return Extrinsics(
        setup,
        _T(),
        INTR,
        "PARK",
        {
            "views_used": 15,
            "position_mm": {"median": 0.1, "max": 0.4},
            "rotation_deg": {"median": 0.01, "max": 0.05},
            "dropped": [{"name": "garbage_0", "reason": "no usable board"}],
        },
        "2026-12-12T11:00:00+00:00",
        _T(0.1, (0.0, 0.0, 0.05)),
        CharucoBoardSpec(),
    )


@pytest.mark.parametrize("setup", ["eye-to-hand", "eye-in-hand"])
def test_round_trip(tmp_path, setup):
    e = _extrinsics(setup)
    path = save_extrinsics(tmp_path / "cam.json", e)
    doc = json.loads(path.read_text())
    assert doc["format"] == "casco-extrinsics" and doc["version"] == 1
    assert ("T_base_camera" in doc) == (setup == "eye-to-hand")
    back = load_extrinsics(path)
    assert back.setup == setup and back.method == "PARK" and back.created == e.created
    np.testing.assert_allclose(back.T_camera, e.T_camera, atol=1e-12)
    np.testing.assert_allclose(back.T_board, e.T_board, atol=1e-12)
    assert back.intrinsics == INTR and back.board == CharucoBoardSpec()
    assert back.residuals == e.residuals
    F = _T(1.0, (0.4, 0.0, 0.5))
    if setup == "eye-to-hand":
        np.testing.assert_allclose(back.T_base_camera, e.T_camera)
        np.testing.assert_allclose(back.camera_in_base(F), e.T_camera)
    else:
        np.testing.assert_allclose(back.camera_in_base(F), F @ e.T_camera)
        with pytest.raises(CalibrationError, match="camera_in_base"):
            _ = back.T_base_camera
        with pytest.raises(CalibrationError, match="needs T_base_flange"):
            back.camera_in_base()


def test_position_quaternion_encoding_is_accepted(tmp_path):
    path = save_extrinsics(tmp_path / "cam.json", _extrinsics())
    doc = json.loads(path.read_text())
    T = np.array(doc["T_base_camera"])
    doc["T_base_camera"] = {"position": T[:3, 3].tolist(), "quaternion": matrix_to_quat(T[:3, :3]).tolist()}
    path.write_text(json.dumps(doc))
    np.testing.assert_allclose(load_extrinsics(path).T_base_camera, T, atol=1e-12)


def test_write_is_atomic_and_leaves_old_file_on_failure(tmp_path):
    path = save_extrinsics(tmp_path / "cam.json", _extrinsics())
    before = path.read_text()
    broken = _extrinsics()
    broken.residuals = {"views_used": object()}  # not JSON-serialisable: the write fails midway
    with pytest.raises(TypeError):
        save_extrinsics(path, broken)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam.json"]


def _mutations():
    def setitem(key, value):
        return lambda d: d.__setitem__(key, value)

    def intr(key, value):
        return lambda d: d["intrinsics"].__setitem__(key, value)

    def delete(*keys):
        def f(d):
            for k in keys[:-1]:
                d = d[k]
            del d[keys[-1]]

        return f

    scaled = (2.0 * np.eye(4)).tolist()
    scaled[3][3] = 1.0
    return [
        ("format", setitem("format", "casco-scene")),
        ("version", setitem("version", 2)),
        ("version", setitem("version", "1")),
        ("setup", setitem("setup", "hand-in-eye")),
        ("T_base_camera", delete("T_base_camera")),
        ("T_base_camera", setitem("T_base_camera", scaled)),
        ("T_base_camera", setitem("T_base_camera", np.eye(4)[:3].tolist())),
        ("T_base_camera", setitem("T_base_camera", {"position": [0, 0, 0], "quaternion": [2.0, 0, 0, 0]})),
        ("T_base_camera", setitem("T_base_camera", {"position": [0, 0], "quaternion": [1.0, 0, 0, 0]})),
        ("T_base_camera", setitem("T_base_camera", "identity")),
        ("T_flange_camera", setitem("T_flange_camera", np.eye(4).tolist())),
        ("T_flange_board", setitem("T_flange_board", [[1, 0], [0, 1]])),
        ("intrinsics", delete("intrinsics")),
        ("intrinsics.fx", intr("fx", -920.0)),
        ("intrinsics.cy", delete("intrinsics", "cy")),
        ("intrinsics.width", intr("width", 1280.5)),
        ("intrinsics.distortion", intr("distortion", [0.1, 0.2, 0.3])),
        ("intrinsics.skew", intr("skew", 0.0)),
        ("board", setitem("board", {"squares_x": 7, "squares_y": 5, "square_length": 0.04, "marker_length": 0.05})),
        ("method", setitem("method", "MAGIC")),
        ("residuals", setitem("residuals", [1, 2])),
        ("residuals.position_mm", setitem("residuals", {"position_mm": {"median": "small"}})),
        ("created", setitem("created", "yesterday")),
        ("created", delete("created")),
        ("camera_pose", setitem("camera_pose", [0, 0, 0])),
    ]


@pytest.mark.parametrize("field, mutate", _mutations(), ids=[f"{f}-{i}" for i, (f, _) in enumerate(_mutations())])
def test_malformed_file_names_field(tmp_path, field, mutate):
    path = save_extrinsics(tmp_path / "cam.json", _extrinsics())
    doc = json.loads(path.read_text())
    mutate(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationFormatError) as exc:
        load_extrinsics(path)
    assert exc.value.field == field, str(exc.value)
    assert str(path) in str(exc.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(CalibrationFormatError, match="does not exist"):
        load_extrinsics(tmp_path / "missing.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(CalibrationFormatError, match="not valid JSON"):
        load_extrinsics(p)
    p.write_text("[1, 2]")
    with pytest.raises(CalibrationFormatError, match="top level"):
        load_extrinsics(p)


def test_writer_refuses_invalid_extrinsics(tmp_path):
    e = _extrinsics()
    e.T_camera = 2.0 * e.T_camera
    with pytest.raises(CascoError, match="T_camera is not a rigid"):
        save_extrinsics(tmp_path / "cam.json", e)
    e = _extrinsics()
    e.method = "MAGIC"
    with pytest.raises(CascoError, match="method"):
        save_extrinsics(tmp_path / "cam.json", e)
    assert not (tmp_path / "cam.json").exists()
