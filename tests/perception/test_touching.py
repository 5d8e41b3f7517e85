"""Touching objects in one view: color edges, gaps a camera sees through, and occlusion splits rejoined.

Each case also runs with ``separate_touching=False`` (plain Euclidean clustering, 12 mm) to show
that the case needs the rule it tests.
"""

from dataclasses import replace

import numpy as np
import pytest

from casco_robot.scene import Goal, Scene
from experiments.scenarios import category, make_object, table_statics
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
