"""Observing at rest on a camera: after an edge the camera observer waits until consecutive depth frames
show the scene still (the robot section's settle_frame_motion / settle_frames, capped by settle_cap)
before the tracker observes. Scripted frames: a small object rocks, then lies still, under sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from casco_app.pipeline import camera_observer, frame_settle
from casco_robot.robot_settings import RobotSettings
from perception.frames import Frame, Intrinsics
from perception.observer import CameraObserver
from perception.settle import FrameSettle, frame_motion, wait_until_still
from tests.execution.helpers import make_scene

K = Intrinsics(150.0, 150.0, 79.5, 59.5, 160, 120)
RNG = np.random.default_rng(4)


def scene_depth(k: int, moving: int) -> np.ndarray:
    """The table at 1 m with 1 mm noise; a 20 x 20 px cup (1.3 % of the image) 10 cm nearer, rocking by 8 mm
    of depth each frame while ``k < moving``, then still."""
    d = 1.0 + RNG.normal(0.0, 0.001, (120, 160))
    d[50:70, 70:90] = 0.9 + (0.008 * (k % 2) if k < moving else 0.0) + RNG.normal(0.0, 0.001, (20, 20))
    d[::7, ::5] = 0.0  # pixels without a measurement
    return d


def frame(k: int, moving: int) -> Frame:
    return Frame(np.zeros((120, 160, 3), np.uint8), scene_depth(k, moving), K, k / 30.0, np.eye(4))


class Script:
    """capture(): the next scripted frame; ``reads`` counts them."""

    def __init__(self, moving: int):
        self.moving, self.reads = moving, 0

    def __call__(self) -> list[Frame]:
        self.reads += 1
        return [frame(self.reads - 1, self.moving)]


class Clock:
    def __init__(self, step: float = 1 / 30):
        self.t, self.step = 0.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def test_a_small_rocking_object_is_motion_and_noise_is_not():
    moving = frame_motion(scene_depth(0, 10), scene_depth(1, 10))
    still = frame_motion(scene_depth(11, 10), scene_depth(12, 10))
    assert moving > 0.006 and still < 0.002
    # one median over the whole image would call the rocking scene still: the table decides it
    a, b = scene_depth(0, 10), scene_depth(1, 10)
    ok = (a > 0) & (b > 0)
    assert np.median(np.abs(a - b)[ok]) < 0.002


def test_the_wait_ends_after_settle_frames_still_frames_and_returns_the_last():
    script = Script(moving=6)  # frames 0..5 rock; 6, 7, 8 still (frame 6 differs from 5: the run starts at 6)
    frames, report = wait_until_still(script, FrameSettle(motion=0.002, frames=3), Clock())
    assert report.still and report.frames == 9 and frames[0].timestamp == pytest.approx(8 / 30)
    assert report.motion < 0.002
    # a scene still from the start: settle_frames frames
    script = Script(moving=0)
    _, report = wait_until_still(script, FrameSettle(frames=3), Clock())
    assert report.still and report.frames == 3


def test_the_wait_gives_up_at_the_cap_and_says_the_scene_was_not_still():
    script = Script(moving=10**6)
    frames, report = wait_until_still(script, FrameSettle(cap=1.0), Clock(step=0.1))
    assert not report.still and report.seconds >= 1.0 and report.motion > 0.006
    assert script.reads == report.frames < 15


class Tracker:
    """Records the frames it observes; the scene it tracks has no objects."""

    class scene:  # noqa: N801
        object_names: list[str] = []

    def __init__(self):
        self.seen = []

    def observe(self, frames, predicted, q):
        self.seen.append(frames[-1].timestamp)
        return type("Obs", (), {"events": lambda self: []})()


class Log:
    enabled = True

    def __init__(self):
        self.events = []

    def log_tracking(self, *args):
        pass

    def log_event(self, clock, text, level="INFO"):
        self.events.append((text, level))


def test_the_camera_observer_tracks_only_once_the_scene_is_still():
    tracker, log = Tracker(), Log()
    obs = CameraObserver(tracker, Script(moving=6), rerun=log, settle=FrameSettle(), now=Clock())
    obs(None, 1.0)
    assert tracker.seen == [pytest.approx(8 / 30)]  # the still run's last frame, not frame 0
    assert obs.settle_reports[0].still and log.events == []
    # a scene that keeps moving is observed at the cap, with a warning
    tracker, log = Tracker(), Log()
    obs = CameraObserver(tracker, Script(moving=10**6), rerun=log, settle=FrameSettle(cap=0.5), now=Clock(0.1))
    obs(None, 2.0)
    assert len(tracker.seen) == 1 and not obs.settle_reports[0].still
    ((text, level),) = log.events
    assert level == "WARN" and "not still after" in text and "observed anyway" in text
    # without a settle rule (the simulated robot settles before it is observed): the first capture
    tracker = Tracker()
    CameraObserver(tracker, Script(moving=6))(None, None)
    assert tracker.seen == [0.0]


def test_the_robot_sections_rule_reaches_the_pipelines_camera_observer():
    robot = RobotSettings(settle_frame_motion=0.003, settle_frames=4, settle_cap=7.0)
    rule = frame_settle(robot)
    assert (rule.motion, rule.frames, rule.cap) == (0.003, 4, 7.0)
    make = camera_observer(lambda backend: Script(moving=0), None, rule)
    built = type("Built", (), {"segmentation": type("Seg", (), {"supports": []})()})()
    backend = type("Backend", (), {"read_joints": lambda self: np.zeros(7)})()
    observer = make(make_scene(), built, backend, Log())
    assert observer.settle is rule
