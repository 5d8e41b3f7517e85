"""An extrinsics matrix rounded by hand is re-orthonormalized with a warning that says how far off it was;
one beyond the stated bound is refused saying how far off it is and what to do (issue 31)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from calibration.errors import CalibrationFormatError
from calibration.extrinsics import load_extrinsics, save_extrinsics
from calibration.transforms import is_rigid, rigidity_error
from calibration.views import REPAIR_MAX, TransformRepairWarning
from perception.frames import load_T_base_camera
from tests.calibration.test_extrinsics import _extrinsics


def _file_with(tmp_path, T) -> tuple:
    path = save_extrinsics(tmp_path / "cam.json", _extrinsics())
    doc = json.loads(path.read_text())
    doc["T_base_camera"] = np.asarray(T).tolist()
    path.write_text(json.dumps(doc))
    return path


def test_a_matrix_rounded_to_4_decimals_is_used_with_a_warning_giving_the_error(tmp_path):
    T = _extrinsics().T_camera
    rounded = np.round(T, 4)
    err = rigidity_error(rounded)
    assert 1e-5 < err < REPAIR_MAX  # refused before as "not a rigid transform"
    path = _file_with(tmp_path, rounded)
    with pytest.warns(TransformRepairWarning) as w:
        back = load_extrinsics(path)
    msg = str(w[0].message)
    assert str(path) in msg and "T_base_camera" in msg and f"{err:.2g} off" in msg and "all its digits" in msg
    assert len(msg.splitlines()) == 1
    assert is_rigid(back.T_camera, tol=1e-12) and np.abs(back.T_camera - T).max() < 1e-4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TransformRepairWarning)
        assert np.allclose(load_T_base_camera(path), back.T_camera)  # what perception then uses


@pytest.mark.parametrize("scale", [1.01, 1.2])
def test_a_matrix_beyond_the_bound_is_refused_saying_how_far_off_it_is(tmp_path, scale):
    T = _extrinsics().T_camera.copy()
    T[:3, :3] *= scale
    path = _file_with(tmp_path, T)
    with pytest.raises(CalibrationFormatError) as e:
        load_extrinsics(path)
    msg = str(e.value)
    assert e.value.field == "T_base_camera" and f"{rigidity_error(T):.2g} off" in msg
    assert f"up to {REPAIR_MAX:g} is re-orthonormalized" in msg and "calibrate again" in msg


def test_a_reflection_is_refused_whatever_its_size(tmp_path):
    T = _extrinsics().T_camera.copy()
    T[:3, 0] *= -1
    with pytest.raises(CalibrationFormatError, match="determinant"):
        load_extrinsics(_file_with(tmp_path, T))


def test_an_exact_matrix_gives_no_warning(tmp_path):
    path = save_extrinsics(tmp_path / "cam.json", _extrinsics())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_extrinsics(path)
