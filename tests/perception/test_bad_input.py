"""Bad input to the pipeline: each case is a clear error or a documented skip, never a crash."""

import numpy as np
import pytest

from casco_robot.scenarios import tabletop
from casco_robot.scene import Goal, Pose, Scene, Shape, StaticObstacle
from perception.decomposition import DecompositionOptions
from perception.frames import Frame, FrameError
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.segmentation import SegmentationOptions, SupportPlaneError, segment_frames
from perception.simcamera import SimulatedCamera


def _opts(**seg):
    return SceneBuildOptions(
        progress=False,
        segmentation=SegmentationOptions(**seg),
        reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False)),
    )


@pytest.fixture(scope="module")
def frame():
    return SimulatedCamera(seed=1).render(tabletop(5, 6, gap=0.03))


def _with_depth(f: Frame, depth) -> Frame:
    return Frame(f.color, depth, f.intrinsics, f.timestamp, f.T_base_camera, f.instance_ids, f.instance_labels)


def test_empty_depth_is_a_frame_error(frame):
    with pytest.raises(FrameError, match="no pixel has a finite positive depth"):
        build_scene(_with_depth(frame, np.zeros_like(frame.depth)), _opts())


def test_all_nan_depth_is_a_frame_error(frame):
    with pytest.raises(FrameError, match="all depth values are NaN"):
        build_scene(_with_depth(frame, np.full_like(frame.depth, np.nan)), _opts())


def test_partly_nan_depth_is_treated_as_missing(frame):
    d = frame.depth.copy()
    d[::3] = np.nan
    r = build_scene(_with_depth(frame, d), _opts())
    assert len(r.scene.objects) == 6


def test_no_support_plane_is_a_support_error():
    # a wall in front of the camera and objects floating in the air: nothing horizontal and large
    wall = StaticObstacle("wall", [Shape.box((0.01, 0.6, 0.4))], Pose.of((0.4, 0.0, 0.3)))
    floating = tabletop(0, 3, gap=0.03)
    scene = Scene("no-table", [wall], floating.objects, floating.q_start, Goal.joints(floating.q_start))
    f = SimulatedCamera().render(scene)
    with pytest.raises(SupportPlaneError, match="no support plane"):
        build_scene(f, _opts())


def test_depth_outside_the_workspace_crop_is_a_support_error(frame):
    with pytest.raises(SupportPlaneError, match="no depth point lies inside the workspace crop"):
        segment_frames(frame, SegmentationOptions(crop_lower=(5.0, 5.0, 5.0), crop_upper=(6.0, 6.0, 6.0)))


def test_cluster_touching_the_crop_boundary_is_skipped_and_reported():
    truth = tabletop(5, 6, gap=0.03)
    f = SimulatedCamera(seed=1).render(truth)
    cut = truth.objects[2]
    lower = (0.0, float(cut.pose.p[1]), -0.1)  # the crop's side runs through object 2
    r = build_scene(f, _opts(crop_lower=lower))
    reasons = [s.reason for s in r.segmentation.skipped]
    assert any("crop boundary" in x for x in reasons), reasons
    inside = [o for o in truth.objects if o is not cut and o.pose.p[1] > cut.pose.p[1] + 0.06]
    assert {truth.objects[s.instance].name for s in r.segments} == {o.name for o in inside}
    assert any("crop boundary" in k["reason"] for k in r.scene.metadata["skipped_clusters"])


def test_cluster_cut_by_the_image_border_is_skipped_and_reported():
    from perception.frames import Intrinsics
    from perception.simcamera import look_at

    truth = tabletop(5, 6, gap=0.03)
    # a narrow camera looking at one object's edge cuts it at the image border
    o = truth.objects[0]
    cam = SimulatedCamera(
        Intrinsics.from_fov(320, 240, 30.0),
        look_at((o.pose.p[0] + 0.6, o.pose.p[1] + 0.04, 0.6), (o.pose.p[0], o.pose.p[1] + 0.04 + 0.12, 0.0)),
    )
    seg = segment_frames(cam.render(truth), SegmentationOptions(min_support_area=0.01))
    assert any("image border" in s.reason for s in seg.skipped), [s.reason for s in seg.skipped]
    for s in seg.segments:
        K = cam.intrinsics
        v, u = np.divmod(seg.cloud.pixel[s.point_index], K.width)
        assert u.min() > 1 and v.min() > 1 and u.max() < K.width - 2 and v.max() < K.height - 2


def test_degenerate_segment_is_a_reconstruction_error_and_the_builder_skips_it(frame, monkeypatch):
    import perception.scene_builder as sb
    from perception.reconstruction import ReconstructionError, reconstruct_segment
    from perception.segmentation import Segment

    seg = segment_frames(frame)
    line = np.c_[np.linspace(0.5, 0.6, 40), np.full(40, 0.1), np.linspace(0.01, 0.05, 40)]
    with pytest.raises(ReconstructionError, match="degenerate footprint"):
        reconstruct_segment(Segment(0, np.arange(40), line, 0), seg.supports[0])
    # one segment failing does not fail the scene: it is skipped with the reason
    calls = {"n": 0}

    def flaky(s, support, label=None, options=None):
        calls["n"] += 1
        if calls["n"] == 2:
            raise ReconstructionError("segment 1: synthetic failure")
        return reconstruct_segment(s, support, label, options)

    monkeypatch.setattr(sb, "reconstruct_segment", flaky)
    r = build_scene(frame, _opts())
    assert len(r.scene.objects) == 5 and len(r.segments) == 5
    assert any(
        "not reconstructed: segment 1: synthetic failure" in k["reason"] for k in r.scene.metadata["skipped_clusters"]
    )
