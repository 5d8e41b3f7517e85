"""Several supports (table top and a shelf board), a configured static layout, and two fused views."""

import numpy as np
import pytest

from casco_robot.scenarios import CATEGORIES, make_object, table_statics, tabletop
from casco_robot.scene import Goal, Pose, Scene, Shape, StaticObstacle
from perception.decomposition import DecompositionOptions
from perception.evaluation import evaluate
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.simcamera import SimulatedCamera, look_at

BOARD_TOP = 0.20


def _opts(**kw):
    return SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False)), **kw
    )


def _shelf_scene() -> Scene:
    board = StaticObstacle("board", [Shape.box((0.2, 0.18, 0.01))], Pose.of((0.55, -0.3, BOARD_TOP - 0.01)))
    cats = {c.label: c for c in CATEGORIES}
    objs = [
        make_object("can_on_board", cats["soda can"], 0.5, -0.3, support_z=BOARD_TOP),
        make_object("box_on_board", cats["cardboard box"], 0.62, -0.22, 0.4, support_z=BOARD_TOP),
        make_object("mug_on_table", cats["mug"], 0.55, 0.15),
        make_object("book_on_table", cats["book"], 0.7, 0.3, -0.3),
    ]
    return Scene("shelf", table_statics() + [board], objs, (0.0,) * 7, Goal.joints((0.0,) * 7))


def test_table_and_shelf_board_are_both_supports_and_objects_sit_on_the_right_one():
    truth = _shelf_scene()
    r = build_scene(SimulatedCamera(seed=4).render(truth), _opts())
    heights = sorted(s.height for s in r.segmentation.supports)
    assert len(heights) == 2 and abs(heights[0]) < 0.005 and abs(heights[1] - BOARD_TOP) < 0.005, heights
    assert len(r.scene.statics) == 2
    e = evaluate(r, truth)
    assert e.count_exact
    for o, seg, rec in zip(r.scene.objects, r.segments, r.objects):
        t = truth.objects[seg.instance]
        want = BOARD_TOP if "board" in t.name else 0.0
        assert abs(r.segmentation.supports[seg.support].height - want) < 0.005, t.name
        assert abs(o.pose.p[2] - rec.height / 2 - want) < 0.005, t.name
    assert max(x.centroid_error for x in e.objects) < 0.01
    # objects on the board stay on the detected board slab
    import mujoco

    from casco_robot.world import World

    world = World(r.scene)
    d = world.make_data()
    x0 = world.get_arrangement(d)
    for _ in range(int(1.0 / world.model.opt.timestep)):
        mujoco.mj_step(world.model, d)
    assert world.get_arrangement(d).deviation(x0)[0].max() < 0.005


def test_configured_static_layout_replaces_detected_supports():
    truth = tabletop(3, 5, gap=0.03)
    layout = table_statics()
    r = build_scene(SimulatedCamera(seed=0).render(truth), _opts(statics=layout))
    assert r.scene.statics == layout
    assert len(r.scene.objects) == 5


@pytest.mark.parametrize("seed", [2, 11])
def test_two_fused_views_reconstruct_at_least_as_well_as_one(seed):
    truth = tabletop(seed, 10, gap=0.03)
    front = SimulatedCamera(T_base_camera=look_at((1.3, 0.0, 0.9), (0.6, 0.0, 0.0)), seed=1)
    side = SimulatedCamera(T_base_camera=look_at((0.6, -0.9, 0.9), (0.6, 0.0, 0.0)), seed=2)
    one = evaluate(build_scene(front.render(truth), _opts()), truth)
    two_r = build_scene([front.render(truth), side.render(truth)], _opts())
    two = evaluate(two_r, truth)
    assert two.count_exact and one.count_exact
    e1 = np.array([o.centroid_error for o in one.objects])
    e2 = np.array([o.centroid_error for o in two.objects])
    assert e2.max() < 0.01 and np.median(e2) <= np.median(e1) + 1e-3
    assert two_r.scene.metadata["frames"] == 2
