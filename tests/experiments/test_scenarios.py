"""The benchmark families: seeded, well-formed, clutter in front of the target, contact needed, solvable."""

import numpy as np
import pytest

from experiments.scenarios import FAMILIES, SHELF_BOARD_Z, TABLE_TOP_Z, footprint_radius, category


def _footprints(scene):
    out = []
    for o in scene.objects:
        cat = category(o.label)
        out.append((o.pose.position[0], o.pose.position[1], footprint_radius(cat)))
    return out


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_families_are_seeded_non_overlapping_and_sized(family):
    lo, hi = {"tabletop": (8, 14), "shelf": (6, 9)}[family]
    for seed in range(12):
        a, b = FAMILIES[family](seed), FAMILIES[family](seed)
        assert [o.name for o in a.objects] == [o.name for o in b.objects]
        assert np.array_equal(a.arrangement().positions, b.arrangement().positions)
        assert lo <= len(a.objects) <= hi, (family, seed, len(a.objects))
        assert a.objects[0].name.startswith("target_") and a.goal.target == a.objects[0].name
        fp = _footprints(a)
        for i in range(len(fp)):
            for j in range(i):
                d = np.hypot(fp[i][0] - fp[j][0], fp[i][1] - fp[j][1])
                assert d >= fp[i][2] + fp[j][2] + 0.003, (family, seed, a.objects[i].name, a.objects[j].name)
        support = TABLE_TOP_Z if family == "tabletop" else SHELF_BOARD_Z
        assert all(o.pose.position[2] > support for o in a.objects)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_objects_stand_between_robot_and_target(family):
    """At least three objects lie in the +-60 deg cone from the target towards the robot, within 0.3 m."""
    for seed in range(12):
        sc = FAMILIES[family](seed)
        t = np.asarray(sc.objects[0].pose.position[:2])
        to_base = -t / np.linalg.norm(t)
        front = 0
        for o in sc.objects[1:]:
            d = np.asarray(o.pose.position[:2]) - t
            dist = np.linalg.norm(d)
            if dist < 0.3 and d @ to_base > np.cos(np.radians(60)) * dist:
                front += 1
        assert front >= 3, (family, seed, front)


def test_unknown_size_is_an_error():
    with pytest.raises(ValueError, match="n_objects"):
        FAMILIES["tabletop"](0, n_objects=0)
