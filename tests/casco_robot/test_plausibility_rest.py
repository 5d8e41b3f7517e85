"""A scene not at rest is refused before planning, naming the object and what is wrong (issue 31)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from casco_app.cli import main
from casco_robot.errors import ImplausibleSceneError
from casco_robot.plausibility import check_plausible
from casco_robot.scenarios import shelf_instance, tabletop_instance
from casco_robot.scene import Pose, Scene
from casco_robot.scene_file import save_scene


def _scene() -> Scene:
    return tabletop_instance(0, 3)


def _at(scene: Scene, i: int, position) -> Scene:
    objs = list(scene.objects)
    objs[i] = replace(objs[i], pose=Pose.of(position, objs[i].pose.quaternion))
    return replace(scene, objects=objs)


def _refusal(scene: Scene) -> str:
    with pytest.raises(ImplausibleSceneError) as e:
        check_plausible(scene, warn=lambda m: None)
    return str(e.value)


def test_an_object_floating_half_a_metre_up_is_refused_as_unsupported():
    s = _scene()
    x, y, _ = s.objects[1].pose.position
    msg = _refusal(_at(s, 1, (x, y, 0.5)))
    assert f"'{s.objects[1].name}' is unsupported" in msg and "within 1 cm" in msg
    assert "nearest surface below it" in msg and "perceived scene" in msg  # the likely cause is named


def test_a_scene_without_a_table_is_refused():
    msg = _refusal(replace(_scene(), statics=[]))
    assert "unsupported" in msg and "nothing below it at all" in msg


def test_an_object_off_the_table_is_refused():
    s = _scene()
    table = s.statics[0]
    edge = table.pose.position[0] + table.shapes[0].size[0]
    msg = _refusal(_at(s, 2, (edge + 0.1, 0.0, s.objects[2].pose.position[2])))
    assert f"'{s.objects[2].name}' is unsupported" in msg and "nothing below it at all" in msg


def test_an_object_whose_centre_hangs_over_the_edge_would_tip():
    s = _scene()
    table = s.statics[0]
    edge = table.pose.position[0] + table.shapes[0].size[0]
    msg = _refusal(_at(s, 2, (edge + 0.01, 0.0, s.objects[2].pose.position[2])))
    assert "would tip over" in msg and s.objects[2].name in msg


@pytest.mark.parametrize("value", [1e300, float("nan")])
def test_absurd_or_non_finite_coordinates_are_refused_before_mujoco_sees_them(value, capfd):
    s = _scene()
    msg = _refusal(_at(s, 0, (value, 0.0, 0.1)))
    assert "non-finite or absurd coordinates" in msg and s.objects[0].name in msg
    assert "unstable" not in capfd.readouterr().err  # MuJoCo never simulated it


def test_an_object_outside_the_workspace_is_refused():
    s = _scene()
    msg = _refusal(_at(s, 0, (0.5, 5.0, 0.1)))
    assert "outside the workspace" in msg and s.objects[0].name in msg


def test_generated_scenes_and_objects_on_shelves_are_at_rest():
    for scene in (tabletop_instance(0), tabletop_instance(7), shelf_instance(0), shelf_instance(3)):
        check_plausible(scene, warn=lambda m: None)  # no refusal


def test_plan_refuses_a_floating_object_in_one_line_with_exit_2_before_any_roadmap(tmp_path, capfd):
    s = _scene()
    x, y, _ = s.objects[1].pose.position
    d = save_scene(_at(s, 1, (x, y, 0.5)), tmp_path / "floating")
    far = save_scene(_at(s, 0, (1e300, 0.0, 0.0)), tmp_path / "far")
    for scene_dir, needle in ((d, "unsupported"), (far, "absurd coordinates")):
        rc = main(["plan", str(scene_dir), "--quiet", "--cache-dir", str(tmp_path / "cache")])
        err = capfd.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith("casco-robot: error:") and needle in lines[0]
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())
    assert np.isfinite(s.objects[0].pose.position).all()


@pytest.mark.parametrize("depth", [0.02, 0.035])
def test_an_overlap_between_1_and_5_cm_is_refused(depth):
    """The refusal is at 1 cm: 2 and 3.5 cm into the table are refused, not warned about."""
    s = _scene()
    x, y, z = s.objects[1].pose.position
    with pytest.raises(ImplausibleSceneError) as e:
        check_plausible(_at(s, 1, (x, y, z - depth)), warn=lambda m: None)
    assert f"{depth * 100:.1f} cm below the top of 'table'" in str(e.value)


def test_two_objects_overlapping_by_3_cm_are_refused():
    s = _scene()
    a, b = s.objects[1], s.objects[2]
    gap = float(np.linalg.norm(np.subtract(a.pose.position[:2], b.pose.position[:2])))
    r = max(np.ptp(a.local_vertices()[:, 0]), np.ptp(a.local_vertices()[:, 1])) / 2
    rb = max(np.ptp(b.local_vertices()[:, 0]), np.ptp(b.local_vertices()[:, 1])) / 2
    direction = np.subtract(b.pose.position[:2], a.pose.position[:2]) / gap
    to = np.r_[np.asarray(a.pose.position[:2]) + direction * (r + rb - 0.03), b.pose.position[2]]
    with pytest.raises(ImplausibleSceneError, match=f"'{b.name}' is .* cm into '{a.name}'|'{a.name}' is .* into"):
        check_plausible(_at(s, 2, to), warn=lambda m: None)
