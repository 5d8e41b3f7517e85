"""A full disk while recording: the frame that does not fit is not there, the file that failed is named,
no temporary is left (issue 31). The disk is simulated: ``full_disk`` gives the process a byte budget
that both OpenCV's own file writes and the project's checked writes draw from."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from casco_robot import jsondoc
from casco_robot.errors import OutputError
from casco_robot.scenarios import tabletop
from perception.frames import Intrinsics
from perception.simcamera import SimulatedCamera, SimulatedSource
from perception.sources import Recorder, RecordingSource, iter_frames
from tests.os_stand_in import full_disk_write, os_with

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def frame():
    cam = SimulatedCamera(Intrinsics.from_fov(320, 240, 69.0), seed=3)
    return next(iter_frames(SimulatedSource(cam, tabletop(4, 5, gap=0.03), n_frames=1)))


def full_disk(monkeypatch, free: int) -> None:
    """``free`` bytes left on the device. OpenCV's imwrite behaves as it does on a full disk (the PNG is cut
    short where the space ends, and it still returns True once anything was written); an ``os.write``
    writes what fits, then fails with ENOSPC."""
    import cv2

    left = [free]

    def imwrite(path, img, *a):
        ok, png = cv2.imencode(Path(path).suffix or ".png", img)
        data = png.tobytes()[: left[0]]
        left[0] -= len(data)
        Path(path).write_bytes(data)
        return len(data) > 0

    monkeypatch.setattr(cv2, "imwrite", imwrite)
    monkeypatch.setattr(jsondoc, "os", os_with(write=full_disk_write(left)))  # one budget with imwrite


def test_a_png_cut_short_by_a_full_disk_is_never_renamed_into_place(tmp_path, frame, monkeypatch):
    rec = Recorder(tmp_path / "rec")
    rec.write(frame)  # one good frame
    full_disk(monkeypatch, free=2000)  # the next color PNG does not fit
    with pytest.raises(OutputError) as e:
        rec.write(frame)
    msg = str(e.value)
    assert "color/000001.png" in msg and "No space left on device" in msg  # the file that failed, not the depth
    files = sorted(str(p.relative_to(tmp_path / "rec")) for p in (tmp_path / "rec").rglob("*") if p.is_file())
    assert files == ["color/000000.png", "depth/000000.png", "instances/000000.png", "recording.json"]
    monkeypatch.undo()
    src = RecordingSource(tmp_path / "rec")  # still readable, up to its last whole frame
    assert len(src) == 1 and src.read() is not None


def test_a_frame_whose_depth_does_not_fit_takes_its_color_image_with_it(tmp_path, frame, monkeypatch):
    import cv2

    color = cv2.imencode(".png", cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))[1].size
    rec = Recorder(tmp_path / "rec")
    full_disk(monkeypatch, free=color + 100)  # the color PNG fits, the depth PNG does not
    with pytest.raises(OutputError, match="depth/000000.png"):
        rec.write(frame)
    assert [p for p in (tmp_path / "rec").rglob("*") if p.is_file()] == []


def test_record_on_a_file_size_limit_is_one_line_naming_the_color_png(tmp_path):
    """A real short write from the kernel: the file-size limit (EFBIG) stands in for a full disk."""
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n"
        "from casco_app.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    out = tmp_path / "rec"
    p = subprocess.run(
        [sys.executable, "-c", code, "record", "--sim", "--objects", "2", "--out", str(out)],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("casco-robot: error:") and "color/000000.png" in lines[0]
    assert [q for q in out.rglob("*") if q.is_file()] == []  # no temporary, no cut-short image
