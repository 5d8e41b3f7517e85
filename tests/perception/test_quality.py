"""Degraded frames: too little valid depth over the table, or far fewer objects than expected."""

import warnings

import pytest

from casco_robot.scenarios import tabletop_instance
from perception.decomposition import DecompositionOptions
from perception.quality import DegradedFrameError, DegradedFrameWarning, check_quality, valid_depth_share
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.simcamera import DepthNoise, SimulatedCamera

OPTS = SceneBuildOptions(
    progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
)


def _view(dropout: float):
    scene = tabletop_instance(2)
    frame = SimulatedCamera(seed=3, noise=DepthNoise(random_dropout=dropout)).render(scene)
    return scene, frame, build_scene(frame, OPTS)


def test_a_clean_view_passes_without_warning():
    scene, frame, built = _view(0.002)
    share, n = valid_depth_share(frame, built.segmentation.supports)
    assert share > 0.95 and n > 10_000
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_quality([frame], built.segmentation.supports, len(built.scene.objects), len(scene.objects)) == []


def test_a_quarter_of_the_depth_missing_warns_and_names_the_share():
    _, frame, built = _view(0.25)
    with pytest.warns(DegradedFrameWarning, match=r"frame 0: only 7\d% of the pixels looking at the table carry depth"):
        out = check_quality([frame], built.segmentation.supports, len(built.scene.objects))
    assert len(out) == 1


def test_95_percent_of_the_depth_missing_is_an_error():
    _, frame, built = _view(0.95)
    share, _ = valid_depth_share(frame, built.segmentation.supports)
    assert 0.03 < share < 0.07
    with pytest.raises(DegradedFrameError, match=r"only 5% of the pixels .* nothing is planned"):
        check_quality([frame], built.segmentation.supports, len(built.scene.objects))


def test_fewer_objects_than_expected_warns_far_fewer_fails():
    _, frame, built = _view(0.002)
    sup = built.segmentation.supports
    with pytest.warns(DegradedFrameWarning, match="perceived 6 objects where 9 are expected"):
        check_quality([frame], sup, 6, 9)
    with pytest.raises(DegradedFrameError, match="perceived 4 objects where 9 are expected"):
        check_quality([frame], sup, 4, 9)
    assert check_quality([frame], sup, 7, 9) == []  # 78 % of them: within the tolerance


@pytest.mark.parametrize("dropout", [0.75, 0.85])
def test_between_10_and_30_percent_valid_depth_is_an_error_not_a_warning(dropout):
    """The stop is at 30 %: a view keeping 15-25 % of its depth is refused (a planted 10 % stop passed)."""
    _, _, built = _view(0.002)  # the table found on the clean view; the degraded frame is only measured
    frame = SimulatedCamera(seed=3, noise=DepthNoise(random_dropout=dropout)).render(tabletop_instance(2))
    share, _ = valid_depth_share(frame, built.segmentation.supports)
    assert 0.12 < share < 0.28, share
    with pytest.raises(DegradedFrameError, match=rf"only {share:.0%} of the pixels .* \(< 30%\)"):
        check_quality([frame], built.segmentation.supports, len(built.scene.objects))
