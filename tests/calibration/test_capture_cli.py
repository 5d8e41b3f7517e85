"""Capture flow with a fake robot and a fake camera that renders what it would see; views directory; CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.capture import CalibrationBackend, CalibrationCamera, capture_and_calibrate
from calibration.cli import calibrate_main
from calibration.errors import CalibrationError, CalibrationFormatError
from calibration.extrinsics import load_extrinsics
from calibration.synthetic import BoardRenderer, RenderOptions, SyntheticRig, look_at_board_poses, noise_image
from calibration.transforms import make_transform, rotation_angle_deg
from calibration.views import CapturedView, load_views, save_views

POS_TOL_MM = 2.0
ROT_TOL_DEG = 0.2


def fake_fk(q: np.ndarray) -> np.ndarray:
    """A stand-in 'arm': q[0:3] ZYX Euler angles, q[3:6] position, q[6] a final roll about the flange z."""
    R = Rotation.from_euler("ZYX", q[:3]).as_matrix() @ Rotation.from_euler("z", q[6]).as_matrix()
    return make_transform(R, q[3:6])


def fake_ik(T: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_euler("ZYX"), T[:3, 3], [0.0]])


class FakeBackend:
    """Moves with a small random tracking error, so measured joints differ from commanded ones."""

    def __init__(self, rng: np.random.Generator):
        self.q = np.array([0.0, 0.0, 0.0, 0.4, 0.0, 0.5, 0.0])
        self.rng = rng
        self.moves: list[np.ndarray] = []

    def read_joints(self) -> np.ndarray:
        return self.q.copy()

    def move_to(self, q) -> None:
        self.moves.append(np.asarray(q, float).copy())
        self.q = np.asarray(q, float) + self.rng.normal(0.0, 2e-3, 7) * np.array([1, 1, 1, 0.5, 0.5, 0.5, 1])


class FakeCamera:
    """Renders the board where the robot's *actual* joints put it; frames listed in `blocked` see only noise."""

    def __init__(self, backend: FakeBackend, rig: SyntheticRig, rng: np.random.Generator, blocked=()):
        self.backend, self.rig, self.rng = backend, rig, rng
        self.renderer = BoardRenderer(rig.spec, rig.intrinsics, RenderOptions(noise_sigma=3.0, blur_sigma=0.8))
        self.blocked = set(blocked)
        self.frames = 0

    def capture(self):
        i, self.frames = self.frames, self.frames + 1
        if i in self.blocked:
            color = noise_image(self.rig.intrinsics, self.rng)
        else:
            color = self.renderer.render(self.rig.camera_board(fake_fk(self.backend.q)), self.rng)
        return color, np.zeros(color.shape[:2], np.float32), float(i)


def joint_poses(rig: SyntheticRig, n: int, seed: int) -> list[np.ndarray]:
    return [fake_ik(rig.flange_pose(C)) for C in look_at_board_poses(rig.spec, n, np.random.default_rng(seed))]


def assert_close(T, T_true):
    dpos = np.linalg.norm(T[:3, 3] - T_true[:3, 3]) * 1000
    drot = rotation_angle_deg(T[:3, :3], T_true[:3, :3])
    assert dpos < POS_TOL_MM and drot < ROT_TOL_DEG, (dpos, drot)


@pytest.mark.parametrize("setup", ["eye-to-hand", "eye-in-hand"])
def test_capture_and_calibrate_writes_true_extrinsics(tmp_path, setup):
    rig = SyntheticRig.default(setup)
    rng = np.random.default_rng(21)
    backend = FakeBackend(rng)
    camera = FakeCamera(backend, rig, rng, blocked={3, 9, 14})
    assert isinstance(backend, CalibrationBackend) and isinstance(camera, CalibrationCamera)
    q_start = backend.read_joints()
    poses = joint_poses(rig, 19, seed=22)
    out = tmp_path / "extrinsics.json"
    result = capture_and_calibrate(
        backend,
        camera,
        poses,
        fake_fk,
        setup=setup,
        out=out,
        board=rig.spec,
        intrinsics=rig.intrinsics,
        save_dir=tmp_path / "views",
    )
    assert camera.frames == 19
    np.testing.assert_allclose(backend.moves[-1], q_start)  # returned to the start configuration
    assert {"view_003", "view_009", "view_014"} <= set(result.bad_views)
    ext = load_extrinsics(out)
    assert ext.setup == setup and ext.intrinsics == rig.intrinsics
    assert_close(ext.T_camera, rig.T_camera)
    assert ext.residuals["views_used"] >= 15
    assert {"view_003", "view_009", "view_014"} <= {r["name"] for r in ext.residuals["rejected"]}

    # The saved views re-run through the CLI with another method give the same answer.
    out2 = tmp_path / "cli.json"
    report = tmp_path / "report.json"
    code = calibrate_main(
        [
            "--from-dir",
            str(tmp_path / "views"),
            "--setup",
            setup,
            "--method",
            "tsai",
            "--out",
            str(out2),
            "--report",
            str(report),
        ]
    )
    assert code == 0
    ext2 = load_extrinsics(out2)
    assert ext2.method == "TSAI"
    assert_close(ext2.T_camera, rig.T_camera)
    assert "view_003" in {r["name"] for r in json.loads(report.read_text())["rejected"]}


def test_capture_calibrates_intrinsics_when_not_given(tmp_path):
    rig = SyntheticRig.default("eye-in-hand")
    rng = np.random.default_rng(31)
    backend = FakeBackend(rng)
    camera = FakeCamera(backend, rig, rng)
    result = capture_and_calibrate(
        backend,
        camera,
        joint_poses(rig, 18, seed=32),
        fake_fk,
        setup="eye-in-hand",
        out=tmp_path / "e.json",
        board=rig.spec,
        intrinsics=None,
    )
    assert result.intrinsics_rms_px is not None and result.intrinsics_rms_px < 0.5
    assert result.intrinsics.fx == pytest.approx(rig.intrinsics.fx, rel=0.01)
    assert_close(result.T_camera, rig.T_camera)


def test_failed_calibration_writes_no_file(tmp_path):
    rig = SyntheticRig.default("eye-to-hand")
    rng = np.random.default_rng(41)
    backend = FakeBackend(rng)
    camera = FakeCamera(backend, rig, rng, blocked=set(range(10)))
    out = tmp_path / "e.json"
    with pytest.raises(CalibrationError, match="only 0 usable"):
        capture_and_calibrate(
            backend,
            camera,
            joint_poses(rig, 5, 42),
            fake_fk,
            setup="eye-to-hand",
            out=out,
            board=rig.spec,
            intrinsics=rig.intrinsics,
        )
    assert not out.exists()
    with pytest.raises(CalibrationError, match=r"joint_poses\[0\] must have 7"):
        capture_and_calibrate(backend, camera, [np.zeros(6)], fake_fk, setup="eye-to-hand", out=out)


def test_views_directory_round_trip_and_errors(tmp_path):
    rig = SyntheticRig.default("eye-to-hand")
    rng = np.random.default_rng(51)
    img = BoardRenderer(rig.spec, rig.intrinsics).render(look_at_board_poses(rig.spec, 1, rng)[0], rng)
    img[0, 0] = (255, 0, 0)  # colour order must survive the PNG round trip
    views = [
        CapturedView("a", img, make_transform(np.eye(3), [0.1, 0.2, 0.3]), np.arange(7.0)),
        CapturedView("b", img[::-1].copy(), np.eye(4)),
    ]
    save_views(tmp_path, views, board=rig.spec, intrinsics=rig.intrinsics)
    vs = load_views(tmp_path)
    assert vs.board == rig.spec and vs.intrinsics == rig.intrinsics
    assert [v.name for v in vs.views] == ["a", "b"]
    np.testing.assert_array_equal(vs.views[0].image, img)
    np.testing.assert_allclose(vs.views[0].T_base_flange, views[0].T_base_flange)
    np.testing.assert_allclose(vs.views[0].joints, np.arange(7.0))
    assert vs.views[1].joints is None

    index = tmp_path / "views.json"
    doc = json.loads(index.read_text())
    for field, mutate in [
        ("views[1].T_base_flange", lambda d: d["views"][1].__setitem__("T_base_flange", [[1, 0, 0], [0, 1, 0]])),
        ("views[0].image", lambda d: d["views"][0].__setitem__("image", "missing.png")),
        ("views[0].image", lambda d: d["views"][0].__setitem__("image", "../escape.png")),
        ("views[1].name", lambda d: d["views"][1].__setitem__("name", "a")),
        ("version", lambda d: d.__setitem__("version", 7)),
        ("intrinsics.fy", lambda d: d["intrinsics"].__setitem__("fy", 0)),
        ("views", lambda d: d.__setitem__("views", [])),
    ]:
        bad = json.loads(json.dumps(doc))
        mutate(bad)
        index.write_text(json.dumps(bad))
        with pytest.raises(CalibrationFormatError) as exc:
            load_views(tmp_path)
        assert exc.value.field == field, str(exc.value)


def test_cli_reports_errors(tmp_path, capsys):
    assert (
        calibrate_main(["--from-dir", str(tmp_path), "--setup", "eye-to-hand", "--out", str(tmp_path / "e.json")]) == 2
    )
    assert "no views.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        calibrate_main(["--from-dir", str(tmp_path), "--setup", "eye-to-hand", "--method", "MAGIC", "--out", "x.json"])
