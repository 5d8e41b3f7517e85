"""Touching objects in one view: color edges, gaps a camera sees through, and occlusion splits rejoined.

Each case also runs with ``separate_touching=False`` (plain Euclidean clustering, 12 mm) to show
that the case needs the rule it tests.
"""

from dataclasses import replace

import numpy as np
import pytest

from casco_robot.scenarios import category, make_object, table_statics
from casco_robot.scene import Goal, Scene
from perception.segmentation import SegmentationOptions, segment_frames
from perception.simcamera import SimulatedCamera


def _scene(*objects) -> Scene:
    return Scene("touching", table_statics(), list(objects), (0.0,) * 7, Goal.joints((0.0,) * 7))


def _instances(scene: Scene, separate: bool, seed: int = 0) -> list[list[int]]:
    """Per segment, the ground-truth instances making up more than 5 % of its pixels."""
    f = SimulatedCamera(seed=seed).render(scene)
    seg = segment_frames(f, SegmentationOptions(separate_touching=separate))
    out = []
    for s in seg.segments:
        ids, n = np.unique(f.instance_ids.ravel()[seg.cloud.pixel[s.point_index]], return_counts=True)
        out.append(sorted(int(i) for i, c in zip(ids, n) if i >= 0 and c > 0.05 * n.sum()))
    return sorted(out)


def _reconstructed(frame, obj, **options) -> tuple[str, float]:
    """The primitive kind of ground-truth instance 0's segment, reconstructed under these segmentation
    options, and its centre's distance from ``obj``'s true pose (m)."""
    from perception.reconstruction import reconstruct_segment

    seg = segment_frames(frame, replace(SegmentationOptions(), **options))
    (s,) = [s for s in seg.segments if s.instance == 0]
    r = reconstruct_segment(s, seg.supports[s.support])
    return r.kind, float(np.linalg.norm(r.pose.p - obj.pose.p))


@pytest.mark.parametrize("seed", [0, 1])
def test_two_mugs_of_one_color_8mm_apart_one_behind_the_other_are_two_objects(seed):
    # the camera looks from +x, over the near mug's rim at the far mug: no color edge between them,
    # but it sees the table through the gap. (At 5 mm the gap's pixels are depth edges and go
    # missing, so nothing tells two same-colored mugs apart: a known limit.)
    mug = category("mug")
    scene = _scene(make_object("mug_a", mug, 0.6, 0.0), make_object("mug_b", mug, 0.688, 0.0))
    assert _instances(scene, True, seed) == [[0], [1]]
    assert _instances(scene, False, seed) == [[0, 1]]


def test_a_can_6mm_from_a_bottle_is_cut_at_the_color_edge():
    # closer than 4.5 mm (``short_link``) links always hold, so texture edges cannot split an object
    scene = _scene(
        make_object("can", category("soda can"), 0.62, 0.0),
        make_object("bottle", category("glass bottle"), 0.62, 0.074),
    )
    assert _instances(scene, True) == [[0], [1]]
    assert _instances(scene, False) == [[0, 1]]


def test_a_book_cut_in_two_by_a_bottle_in_front_is_one_object():
    # the camera looks from +x: the bottle at x = 0.66 hides the middle of the book at x = 0.55
    book = make_object("book", category("book"), 0.55, 0.0, yaw=np.pi / 2)
    bottle = make_object("bottle", category("glass bottle"), 0.66, 0.0)
    scene = _scene(book, bottle)
    assert _instances(scene, True) == [[0], [1]]
    opts_no_merge = replace(SegmentationOptions(), merge_hidden=1.1)  # the rejoin switched off
    f = SimulatedCamera(seed=0).render(scene)
    pieces = [s for s in segment_frames(f, opts_no_merge).segments if s.instance == 0]
    assert len(pieces) == 2, "the case must really split the book without the rejoin"


def test_two_cans_of_one_color_behind_one_bottle_stay_two_objects():
    # the bottle hides the line between the cans, and their joint footprint (a stadium) fills its
    # rectangle by 0.92: only the free space at the rectangle's corners (the camera sees the table
    # where one joint box would have to be) keeps them apart
    can = category("food can")
    scene = _scene(
        make_object("bottle", category("plastic bottle"), 0.644, 0.08),
        make_object("can_a", can, 0.584, 0.135),
        make_object("can_b", can, 0.593, 0.004),
    )
    assert _instances(scene, True) == [[0], [1], [2]]
    f = SimulatedCamera(seed=0).render(scene)
    no_free_space = replace(SegmentationOptions(), merge_free=1.0)
    merged = [s for s in segment_frames(f, no_free_space).segments if s.instance in (1, 2)]
    assert len(merged) == 1, "the case must really merge the cans without the free-space test"


def test_a_bowl_cut_in_two_by_a_bottle_in_front_is_one_cylinder_centred_within_1cm():
    # a disc cut by a shadow fills its rectangle by less than pi/4: the rejoin rests on one
    # cylinder (the pieces' enclosing circle) lying where no camera sees past its top
    from perception.reconstruction import reconstruct_segment

    bowl = make_object("bowl", category("bowl"), 0.446, -0.062)
    bottle = make_object("bottle", category("glass bottle"), 0.592, -0.056)
    scene = _scene(bowl, bottle)
    f = SimulatedCamera(seed=0).render(scene)
    seg = segment_frames(f)
    pieces = [s for s in seg.segments if s.instance == 0]
    assert len(pieces) == 1
    r = reconstruct_segment(pieces[0], seg.supports[pieces[0].support])
    assert r.kind == "cylinder"
    assert np.linalg.norm(r.pose.p - bowl.pose.p) < 0.01
    opts_no_merge = replace(SegmentationOptions(), merge_hidden=1.1)
    assert len([s for s in segment_frames(f, opts_no_merge).segments if s.instance == 0]) == 2


def test_a_candle_beside_a_can_of_near_chromaticity_is_cut_at_the_dropped_depth_edge():
    # cream and grey differ by 0.034 in chromaticity (< color_edge): the link across the 6 mm gap
    # is a weak color edge, and the sensor dropped the gap's pixels (a depth edge)
    scene = _scene(
        make_object("can", category("food can"), 0.551, -0.028),
        make_object("candle", category("candle"), 0.587, -0.098),
    )
    assert _instances(scene, True) == [[0], [1]]
    f = SimulatedCamera(seed=0).render(scene)
    no_edges = replace(SegmentationOptions(), missing_run=0, depth_jump=0.0)
    merged = [s for s in segment_frames(f, no_edges).segments if s.instance in (0, 1)]
    assert len(merged) == 1, "the case must really merge them without the depth-edge test"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_wine_glass_3mm_behind_a_mug_is_cut_at_the_color_edge_and_crease(seed):
    # closer than short_link the links used to hold whatever the color: the mug's rim and the glass
    # behind it meet in a concave crease (normals estimated per color region) across a color edge
    scene = _scene(
        make_object("mug", category("mug"), 0.661, -0.18),
        make_object("glass", category("wine glass"), 0.583, -0.182),
    )
    assert _instances(scene, True, seed) == [[0], [1]]


@pytest.mark.parametrize("seed", [0, 1])
def test_a_sponge_partly_hidden_by_a_wine_glass_is_completed_to_a_box_within_12mm(seed):
    # the glass in front cuts a corner off the sponge's footprint: the visible part's hull is
    # ~28 mm off; the box grown into the occluded space (sides put mid-way) is within 12 mm
    sponge = make_object("sponge", category("sponge"), 0.633, -0.11, yaw=np.radians(55.6))
    scene = _scene(sponge, make_object("glass", category("wine glass"), 0.723, -0.078))
    f = SimulatedCamera(seed=seed).render(scene)
    errors = {on: _reconstructed(f, sponge, complete_hidden=on) for on in (True, False)}
    assert errors[True][0] == "box" and errors[True][1] < 0.012, errors
    assert errors[False][1] > 0.02, f"the case must really need the completion: {errors}"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_can_in_front_of_a_glass_seen_from_two_views_stays_two_objects(seed):
    # grey can and bluish glass 7 mm apart differ by 0.055 in chromaticity (a weak edge). The side
    # view sees the can's rim just in front of the glass's side: their crease shows only if each
    # voxel's normal faces a camera that saw it (the front camera is nearer, and sees neither side)
    from perception.simcamera import look_at

    scene = _scene(
        make_object("can", category("food can"), 0.584, 0.135),
        make_object("glass", category("glass of water"), 0.59, 0.217),
    )
    side = SimulatedCamera(T_base_camera=look_at((0.6, -0.9, 0.9), (0.6, 0.0, 0.0)), seed=seed + 10)
    frames = [SimulatedCamera(seed=seed).render(scene), side.render(scene)]
    seg = segment_frames(frames)
    owners = []
    for s in seg.segments:
        fi, px = seg.cloud.frame_index[s.point_index], seg.cloud.pixel[s.point_index]
        ids = np.concatenate([frames[k].instance_ids.ravel()[px[fi == k]] for k in range(2)])
        u, n = np.unique(ids[ids >= 0], return_counts=True)
        owners.append(sorted(int(i) for i, c in zip(u, n) if c > 0.05 * n.sum()))
    assert sorted(owners) == [[0], [1]]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_mug_seen_as_a_sliver_beside_a_bottle_is_completed_to_its_cylinder_within_6mm(seed):
    # the bottle in front hides all but a sliver of the mug: the sliver's outline is an arc of the
    # mug's rim on 50-60 % of it, too short for the unconditional arc completion (60 %); the disc
    # lies in the bottle's shadow (no camera sees past it) and clear of the bottle, so it is kept
    mug = make_object("mug", category("mug"), 0.4727, 0.1642)
    scene = _scene(mug, make_object("bottle", category("glass bottle"), 0.56, 0.128))
    f = SimulatedCamera(seed=seed).render(scene)
    # 1.0: the occlusion-checked completion switched off
    errors = {arc: _reconstructed(f, mug, arc_occluded=arc) for arc in (0.5, 1.0)}
    assert errors[0.5][0] == "cylinder" and errors[0.5][1] < 0.006, errors
    assert errors[1.0][1] > 0.02, f"the case must really need the completion: {errors}"


def test_an_arc_whose_circle_would_lie_in_seen_free_space_is_not_completed():
    # a 41-point sliver of the mug (the bottle hides nearly all of it): one circle through 64 % of
    # its outline has a 28 mm radius, 60 mm off the mug; the camera sees the table inside that disc
    from scipy.spatial import ConvexHull

    from perception.occlusion import occluded_disc

    scene = _scene(
        make_object("mug", category("mug"), 0.4727, 0.1642),
        make_object("bottle", category("glass bottle"), 0.56, 0.14),
    )
    f = SimulatedCamera(seed=1).render(scene)
    seg = segment_frames(f)
    (mug,) = [s for s in seg.segments if s.instance == 0]
    (bottle,) = [s for s in seg.segments if s.instance == 1]
    hull = mug.points[ConvexHull(mug.points[:, :2]).vertices, :2]
    z = float(np.percentile(mug.points[:, 2], 95)) - 0.003
    assert occluded_disc(hull, z, [], [f], SegmentationOptions()) is None
    # the bottle's own footprint is a whole disc in no free space: accepted
    bh = bottle.points[ConvexHull(bottle.points[:, :2]).vertices, :2]
    prim = occluded_disc(bh, float(np.percentile(bottle.points[:, 2], 95)) - 0.003, [], [f], SegmentationOptions())
    assert prim is not None and prim[0] == "cylinder" and abs(prim[2] - 0.035) < 0.004


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_bottles_of_one_color_6mm_apart_side_by_side_are_two_objects(seed):
    # no color edge, no concave crease the normals show, and the camera never sees the table
    # through the 6 mm gap (its pixels are depth edges the sensor drops): only the two
    # depth-continuous image surfaces, which the dropped gap separates, tell the bottles apart
    bottle = category("plastic bottle")
    scene = _scene(make_object("a", bottle, 0.6653, -0.0727), make_object("b", bottle, 0.6339, -0.0145))
    f = SimulatedCamera(seed=seed).render(scene)
    for px, expect in ((100, 2), (0, 1)):  # 0: the surface test switched off
        seg = segment_frames(f, replace(SegmentationOptions(), surface_pixels=px))
        owners = sorted(s.instance for s in seg.segments if s.label_purity > 0.9)
        assert len(seg.segments) == expect and (expect == 1 or owners == [0, 1]), (px, owners, len(seg.segments))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_sponge_cut_along_its_long_side_by_a_bottles_shadow_is_grown_into_it_within_8mm(seed):
    # the bottle in front hides the sponge's +y 36 mm: the visible 24 mm strip fills its rectangle,
    # so it would be taken whole (18 mm off); its +y outline follows the bottle's shadow edge
    # (the bottle's points projected from the camera onto the sponge's top plane), so that side
    # is a cut and grows into the occluded space
    sponge = make_object("sponge", category("sponge"), 0.5, 0.0)
    scene = _scene(sponge, make_object("bottle", category("glass bottle"), 0.6, 0.03))
    f = SimulatedCamera(seed=seed).render(scene)
    errors = {on: _reconstructed(f, sponge, complete_cut=on) for on in (True, False)}
    assert errors[True][0] == "box" and errors[True][1] < 0.008, errors
    assert errors[False][1] > 0.015, f"the case must really need the cut test: {errors}"
