"""The benchmark families: seeded, well-formed, clutter in front of the target, contact needed, solvable."""

import numpy as np
import pytest

from casco_robot.scenarios import FAMILIES, SHELF_BOARD_Z, TABLE_TOP_Z, category, footprint_radius


def _footprints(scene):
    out = []
    for o in scene.objects:
        cat = category(o.label)
        out.append((o.pose.position[0], o.pose.position[1], footprint_radius(cat)))
    return out


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_families_are_seeded_non_overlapping_and_sized(family):
    lo, hi = {"tabletop": (7, 11), "shelf": (6, 8)}[family]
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


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_layout_has_a_cascade_side_and_a_free_side(family):
    """A level 0-1 ring object with a level 3-4 object 0.5-1.5 cm behind it; a level 1-2 ring object with space behind."""
    levels = set()
    for seed in range(20):
        sc = FAMILIES[family](seed)
        st = sc.metadata["structure"]
        by = {o.name: o for o in sc.objects}
        front, behind, free = by[st["cascade_front"]], by[st["cascade_behind"]], by[st["free_front"]]
        assert front.risk_level <= 1 and behind.risk_level >= 3 and 1 <= free.risk_level <= 2, (family, seed)
        gap = (
            np.hypot(*(np.asarray(front.pose.position[:2]) - behind.pose.position[:2]))
            - footprint_radius(category(front.label))
            - footprint_radius(category(behind.label))
        )
        assert 0.005 - 1e-9 <= gap <= 0.015 + 1e-9, (family, seed, gap)
        t = np.asarray(sc.objects[0].pose.position[:2])
        # the two ring objects stand on opposite sides of the approach axis (target -> base)
        axis = -t / np.linalg.norm(t)

        def side(o):
            d = np.asarray(o.pose.position[:2]) - t  # noqa: B023
            return np.sign(axis[0] * d[1] - axis[1] * d[0])  # noqa: B023

        assert side(front) == -side(free), (family, seed)
        # nothing stands within 8 cm behind the free side's ring object (away from the target)
        out = np.asarray(free.pose.position[:2]) - t
        out /= np.linalg.norm(out)
        probe = np.asarray(free.pose.position[:2]) + (footprint_radius(category(free.label)) + 0.04) * out
        for o in sc.objects:
            if o.name != free.name:
                assert (
                    np.hypot(*(np.asarray(o.pose.position[:2]) - probe)) > footprint_radius(category(o.label)) + 0.01
                ), (family, seed, o.name)
        levels |= {o.risk_level for o in sc.objects}
    assert 4 in levels


def test_unknown_size_is_an_error():
    with pytest.raises(ValueError, match="n_objects"):
        FAMILIES["tabletop"](0, n_objects=0)
