"""The household family of mesh objects: convex parts, true centroids, packed gaps, rendered."""

import numpy as np
import pytest

from casco_robot.household import (
    KINDS,
    _polygon_gap,
    center_of_mass,
    footprint,
    household_instance,
    household_object,
    parts_volume,
)


@pytest.mark.parametrize("k", KINDS, ids=lambda k: k.name)
def test_every_kind_is_convex_parts_with_its_frame_at_its_bounding_box_center(k):
    import trimesh

    obj = household_object("o", k, 0.6, 0.0, 0.3, np.random.default_rng(0))
    v = obj.local_vertices()
    assert np.allclose(v.min(axis=0) + v.max(axis=0), 0.0, atol=1e-9)
    assert np.isfinite(center_of_mass(obj.shapes)).all()
    lowest = obj.pose.p[2] + obj.local_vertices()[:, 2].min()
    assert lowest == pytest.approx(0.0, abs=1e-9)  # resting on the table
    for s in obj.shapes:
        if s.kind == "mesh":
            m = trimesh.Trimesh(s.vertices, s.faces)
            assert m.is_volume and m.volume == pytest.approx(m.convex_hull.volume, rel=1e-6)
    # parts do not overlap: their summed volume is the union's (sampled)
    pts = np.random.default_rng(1).uniform(obj.local_vertices().min(0), obj.local_vertices().max(0), (20000, 3))
    inside = np.zeros(len(pts), dtype=int)
    for s in obj.shapes:
        from casco_robot.household import _part_contains

        inside += _part_contains(s, pts)
    box = np.prod(obj.local_vertices().max(0) - obj.local_vertices().min(0))
    assert (inside > 1).mean() < 0.01
    assert (inside > 0).mean() * box == pytest.approx(parts_volume(obj.shapes), rel=0.1)


def test_the_family_is_seeded_and_packed():
    a, b = household_instance(3), household_instance(3)
    assert [o.name for o in a.objects] == [o.name for o in b.objects]
    assert all(np.allclose(o.pose.p, p.pose.p) for o, p in zip(a.objects, b.objects))
    assert 8 <= len(a.objects) <= 12
    from casco_robot.geometry import quat_to_matrix

    feet = []
    for o in a.objects:
        R = quat_to_matrix(o.pose.q)
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        feet.append(footprint(o.shapes, yaw) + o.pose.p[:2])
    for i, f in enumerate(feet):
        gaps = [_polygon_gap(f, g) for j, g in enumerate(feet) if j != i]
        assert min(gaps) >= 0.0049 and min(gaps) <= 0.025  # no overlap, a neighbour within the family's gaps


def test_the_simulated_camera_renders_every_kind():
    from casco_robot.household import kind
    from casco_robot.robot import Q_HOME
    from casco_robot.scenarios import table_statics
    from casco_robot.scene import Goal, Scene
    from perception.simcamera import SimulatedCamera

    rng = np.random.default_rng(0)
    objs = [
        household_object(f"o{i}", k, 0.45 + 0.12 * (i % 4), -0.27 + 0.18 * (i // 4), 0.4, rng)
        for i, k in enumerate(KINDS)
    ]
    scene = Scene("kinds", table_statics(), objs, tuple(Q_HOME.tolist()), Goal.at_object("o0"))
    f = SimulatedCamera(seed=0).render(scene)
    ids = f.instance_ids
    assert ids is not None
    assert (np.bincount(ids[ids >= 0], minlength=len(objs)) > 100).all()
    assert kind("lemon").label == "lemon"
