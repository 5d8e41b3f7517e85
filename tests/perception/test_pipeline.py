"""Simulated camera -> Scene over 20 generated tabletop scenes (noise on, one view, CoACD off: hulls only).

Centroid = the completed body's center (pose position) vs the true object center.
"""

import mujoco
import numpy as np
import pytest

from casco_robot.scenarios import TABLE_TOP_Z, tabletop
from casco_robot.scene_file import load_scene, save_scene
from casco_robot.world import World
from perception.decomposition import DecompositionOptions
from perception.evaluation import evaluate
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.simcamera import SimulatedCamera, look_at

N_SCENES = 20
N_OBJECTS = 10
CAMERA_EYE = (1.3, 0.0, 0.9)
TABLE_CENTER = (0.6, 0.0, 0.0)


def _options():
    return SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
    )


@pytest.fixture(scope="module")
def runs():
    cam = SimulatedCamera(T_base_camera=look_at(CAMERA_EYE, TABLE_CENTER), seed=7)
    assert cam.noise.enabled
    out = []
    for seed in range(N_SCENES):
        truth = tabletop(seed, N_OBJECTS, gap=0.03)
        result = build_scene(cam.render(truth), _options())
        out.append((truth, result, evaluate(result, truth, TABLE_TOP_Z)))
    return out


def test_object_count_exact_when_objects_are_3cm_apart(runs):
    bad = [(t.name, e.n_true, e.n_found, e.duplicates, e.unmatched) for t, _, e in runs if not e.count_exact]
    assert not bad, bad


def test_labels_come_from_ground_truth_masks(runs):
    assert all(o.label_correct for _, _, e in runs for o in e.objects)
    purity = [s.label_purity for _, r, _ in runs for s in r.segments]
    assert min(purity) > 0.95


def test_centroid_error_median_below_1cm_and_max_below_2cm(runs):
    err = np.array([o.centroid_error for _, _, e in runs for o in e.objects])
    assert len(err) == N_SCENES * N_OBJECTS
    assert np.median(err) < 0.01, np.median(err)
    assert err.max() < 0.02, err.max()


def test_support_plane_height_within_5mm(runs):
    for t, r, e in runs:
        assert len(r.segmentation.supports) == 1, (t.name, [s.height for s in r.segmentation.supports])
        assert e.support_height_error < 0.005, (t.name, e.support_height_error)


def test_volume_within_30_percent_for_boxes_and_cylinders(runs):
    ratios = [(o.truth, o.true_kind, o.kind, o.volume_ratio) for _, _, e in runs for o in e.objects]
    assert {k for _, k, _, _ in ratios} == {"box", "cylinder"}
    bad = [r for r in ratios if abs(r[3] - 1.0) > 0.30]
    assert not bad, bad


def test_most_bodies_are_fitted_primitives_of_the_right_kind(runs):
    kinds = [(o.true_kind, o.kind) for _, _, e in runs for o in e.objects]
    right = sum(a == b for a, b in kinds)
    assert right / len(kinds) > 0.9, kinds


def test_objects_carry_mass_crop_and_color(runs):
    for _, r, _ in runs:
        for o in r.scene.objects:
            assert (
                o.mass > 0 and o.crop is not None and o.crop.ndim == 3 and o.crop.shape[0] > 5 and o.crop.shape[1] > 5
            )
            assert o.risk_level is None


@pytest.mark.parametrize("k", range(N_SCENES))
def test_reconstructed_scene_compiles_and_stays_at_rest_for_1s(runs, k):
    _, r, _ = runs[k]
    world = World(r.scene)
    d = world.make_data()
    x0 = world.get_arrangement(d)
    for _ in range(int(1.0 / world.model.opt.timestep)):
        mujoco.mj_step(world.model, d)
    dp, _ = world.get_arrangement(d).deviation(x0)
    assert dp.max() < 0.005, dp


def test_scene_round_trips_through_the_scene_file_format(runs, tmp_path):

    _, r, _ = runs[0]
    save_scene(r.scene, tmp_path / "perceived")
    back = load_scene(tmp_path / "perceived")
    assert [o.name for o in back.objects] == [o.name for o in r.scene.objects]
    assert np.allclose(back.arrangement().positions, r.scene.arrangement().positions)
