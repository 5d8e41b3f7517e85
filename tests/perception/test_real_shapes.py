"""Perception of household shapes: masses from the category's bulk density, the mesh family, occlusion
splits behind a tall box, lying round bodies."""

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
