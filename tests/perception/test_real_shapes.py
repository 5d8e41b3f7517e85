"""Perception of household shapes: masses from the category's bulk density, the mesh family, occlusion
splits behind a tall box, lying round bodies."""

import numpy as np
import pytest

from casco_robot.densities import density_of
from casco_robot.robot import Q_HOME
from casco_robot.scenarios import category, make_object, table_statics
from casco_robot.scene import Goal, Scene
from perception.decomposition import DecompositionOptions
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.simcamera import SimulatedCamera


def _hulls() -> SceneBuildOptions:
    return SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
    )


def _scene(objects) -> Scene:
    return Scene("shapes", table_statics(), objects, tuple(Q_HOME.tolist()), Goal.at_object(objects[0].name))


def test_household_objects_weigh_their_category_density():
    objs = [
        make_object("can", category("food can"), 0.55, -0.1),
        make_object("milk", category("milk carton"), 0.6, 0.1),
    ]
    objs[1].label = "carton of milk"
    r = build_scene(SimulatedCamera(seed=0).render(_scene(objs)), _hulls())
    by_label = {o.label: (o, rec) for o, rec in zip(r.scene.objects, r.objects)}
    can, can_rec = by_label["food can"]
    assert can.mass == pytest.approx(800.0 * can_rec.volume)
    milk, milk_rec = by_label["carton of milk"]
    assert milk.mass == pytest.approx(density_of("milk carton") * milk_rec.volume)
    for o, t in ((can, objs[0]), (milk, objs[1])):
        assert o.mass == pytest.approx(t.mass, rel=0.15), o.label


def _cans_behind_a_cereal_box() -> Scene:
    # the box (28 cm tall, broad face to the camera at +x) hides everything of the cans but a
    # 1.5 cm band of their tops: 1 cm below the top every sample between them is hidden
    from casco_robot.household import household_object, kind

    rng = np.random.default_rng(0)
    return _scene(
        [
            household_object("can_a", kind("food can"), 0.495, -0.0425, 0.0, rng),
            household_object("can_b", kind("food can"), 0.495, 0.0425, 0.0, rng),
            household_object("box", kind("cereal box"), 0.69, 0.0, np.pi / 2, rng),
        ]
    )


def test_two_cans_behind_a_tall_box_are_not_one_box():
    from dataclasses import replace

    from perception.footprint import rect_fill
    from perception.occlusion import one_primitive_fits
    from perception.segmentation import segment_frames
    from perception.segments import SegmentationOptions

    f = SimulatedCamera(seed=0).render(_cans_behind_a_cereal_box())
    opts = SegmentationOptions()
    cans = [s for s in segment_frames(f, opts).segments if s.instance in (0, 1)]
    assert sorted(s.instance for s in cans) == [0, 1]
    pa, pb = cans[0].points, cans[1].points
    top = max(np.percentile(pa[:, 2], 95), np.percentile(pb[:, 2], 95))
    # the table between the cans shows in the band of their tops the camera sees
    assert one_primitive_fits([pa, pb], top, [f], opts, rect_fill(np.concatenate([pa, pb])[:, :2])) is None
    # with the hidden-line test off, the free-space test alone keeps them apart
    no_line_test = replace(opts, merge_hidden=0.0)
    assert sorted(s.instance for s in segment_frames(f, no_line_test).segments if s.instance in (0, 1)) == [0, 1]


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0])
def test_a_lying_can_is_a_lying_cylinder(yaw):
    from casco_robot.household import household_object, kind, parts_volume

    rng = np.random.default_rng(0)
    objs = [
        household_object("can", kind("lying food can"), 0.6, -0.1, yaw, rng),
        make_object("box", category("cardboard box"), 0.6, 0.12, 0.3),  # 7 x 8 cm, 10 cm high
        household_object("upright", kind("food can"), 0.45, 0.1, 0.0, rng),
    ]
    r = build_scene(SimulatedCamera(seed=0).render(_scene(objs)), _hulls())
    got = {objs[s.instance].name: (o, rec) for o, s, rec in zip(r.scene.objects, r.segments, r.objects)}
    can, rec = got["can"]
    assert rec.kind == "lying cylinder"
    assert np.linalg.norm(can.pose.p - objs[0].pose.p) < 0.005
    assert rec.volume == pytest.approx(parts_volume(objs[0].shapes), rel=0.15)
    axis = can.pose.matrix()[:3, :3] @ can.shapes[0].pose.matrix()[:3, 2]
    true_axis = objs[0].pose.matrix()[:3, 0]
    assert abs(axis @ true_axis) > np.cos(np.radians(5))
    assert got["box"][1].kind == "box" and got["upright"][1].kind == "cylinder"


def test_tapered_and_necked_bottles_are_placed_by_their_whole_silhouette():
    # the footprint of a body narrowing upwards is its base's front arc: its enclosing circle sat
    # 14-17 mm towards the camera; each height's arc about one axis places it
    from casco_robot.household import household_object, kind, parts_volume

    rng = np.random.default_rng(0)
    objs = [
        household_object("tapered", kind("tapered bottle"), 0.6, -0.15, 0.0, rng),
        household_object("wine", kind("wine bottle"), 0.6, 0.0, 0.0, rng),
        make_object("soda", category("soda can"), 0.45, 0.1),
        make_object("vase", category("ceramic vase"), 0.45, -0.1),  # 20 cm high: its top face is no taper
    ]
    r = build_scene(SimulatedCamera(seed=0).render(_scene(objs)), _hulls())
    got = {objs[s.instance].name: (o, rec) for o, s, rec in zip(r.scene.objects, r.segments, r.objects)}
    for name in ("tapered", "wine"):
        o, rec = got[name]
        t = objs[[x.name for x in objs].index(name)]
        assert rec.kind == "revolution", name
        assert np.linalg.norm(o.pose.p[:2] - t.pose.p[:2]) < 0.004, name
        assert np.linalg.norm(o.pose.p - t.pose.p) < 0.006, name
        assert rec.volume == pytest.approx(parts_volume(t.shapes), rel=0.15), name
        assert all(s.kind == "mesh" for s in o.shapes) and 2 <= len(o.shapes) <= 8
    assert got["soda"][1].kind == "cylinder" and got["vase"][1].kind == "cylinder"  # one radius: the primitive


def test_a_cereal_box_lying_flat_is_an_object_not_a_shelf_board():
    # its top, 28 x 19 cm 7 cm above the table, is a plane larger than min_support_area; taken as a
    # board it swallowed the top of every object reaching its height and split the rest
    from casco_robot.household import household_object, kind

    rng = np.random.default_rng(0)
    objs = [
        household_object("box", kind("lying cereal box"), 0.6, 0.12, 0.0, rng),
        household_object("can", kind("lying food can"), 0.6, -0.1, 0.0, rng),
        household_object("upright", kind("food can"), 0.4, -0.12, 0.0, rng),
        # walls crossing the box top's height far apart: the plane's inliers span 50 cm, its top 28
        household_object("bottle_a", kind("wine bottle"), 0.45, -0.3, 0.0, rng),
        household_object("bottle_b", kind("wine bottle"), 0.78, 0.3, 0.0, rng),
    ]
    r = build_scene(SimulatedCamera(seed=0).render(_scene(objs)), _hulls())
    assert len(r.segmentation.supports) == 1
    assert sorted((s.instance, round(s.label_purity, 1)) for s in r.segments) == [(i, 1.0) for i in range(5)]
    box = [rec for s, rec in zip(r.segments, r.objects) if s.instance == 0][0]
    assert box.kind == "box" and box.height == pytest.approx(0.07, abs=0.004)


def test_the_top_band_test_still_rejoins_a_book_cut_by_a_shadow():
    # its pieces' rectangle overshoots the book: 2.5 mm below the top the camera sees past 5 % of
    # it (1 cm below, 3 %); the top band's own tolerance (merge_free_top) keeps the rejoin
    from casco_robot.scenarios import tabletop
    from perception.segmentation import segment_frames

    scene = tabletop(13, 10, gap=0.005)
    f = SimulatedCamera(seed=0).render(scene)
    assert [s.instance for s in segment_frames(f).segments].count(scene.object_index("book_4")) == 1
