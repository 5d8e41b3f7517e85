import json
import shutil

import numpy as np
import pytest

from casco_robot.errors import SceneFormatError
from casco_robot.geometry import yaw_quat
from casco_robot.scenarios import tabletop
from casco_robot.scene import Arrangement, Goal, MovableObject, Pose, Scene, Shape
from casco_robot.scene_file import load_scene, save_scene


def rich_scene() -> Scene:
    s = tabletop(seed=2, n_objects=5)
    verts = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05], [0.0123456789012345, 0.02, 0.03]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    crop = (np.arange(12 * 10 * 3) % 251).astype(np.uint8).reshape(12, 10, 3)
    s.objects.append(
        MovableObject(
            "scanned",
            "mug",
            [Shape.mesh(verts, faces, Pose.of((0.001, 0, 0)))],
            Pose.of((0.5, 0.3, 0.05), yaw_quat(0.3)),
            0.25,
            0.7,
            3,
            "fragile ceramic",
            True,
            (0.1, 0.2, 0.3, 1.0),
            crop,
        )
    )
    s.metadata["note"] = {"a": [1, 2.5]}
    return s


def test_save_load_round_trip_is_exact(tmp_path):
    s = rich_scene()
    save_scene(s, tmp_path / "sc")
    back = load_scene(tmp_path / "sc")
    assert back == s
    assert back.arrangement() == s.arrangement()
    assert np.array_equal(back.objects[-1].shapes[0].vertices, s.objects[-1].shapes[0].vertices)
    # saving over an existing scene replaces it whole
    s2 = tabletop(seed=4, n_objects=3)
    save_scene(s2, tmp_path / "sc")
    assert load_scene(tmp_path / "sc" / "scene.json") == s2


def test_failed_save_leaves_previous_file_intact(tmp_path):
    s = tabletop(seed=0, n_objects=3)
    save_scene(s, tmp_path / "sc")
    bad = tabletop(seed=1, n_objects=3)
    bad.metadata["x"] = float("nan")  # not representable in strict JSON
    with pytest.raises(ValueError):
        save_scene(bad, tmp_path / "sc")
    assert load_scene(tmp_path / "sc") == s
    assert [p.name for p in tmp_path.iterdir()] == ["sc"]  # no temporary left behind


def _corrupt(tmp_path, mutate):
    s = rich_scene()
    save_scene(s, tmp_path / "sc")
    f = tmp_path / "sc" / "scene.json"
    doc = json.loads(f.read_text())
    mutate(doc, tmp_path / "sc")
    f.write_text(json.dumps(doc))
    return tmp_path / "sc"


@pytest.mark.parametrize(
    "mutate, field, words",
    [
        (lambda d, p: d["objects"][1].pop("mass"), "objects[1].mass", "missing"),
        (lambda d, p: d["objects"][0].update(friction="high"), "objects[0].friction", "expected a number"),
        (
            lambda d, p: d["objects"][2]["pose"].update(quaternion=[1, 1, 0, 0]),
            "objects[2].pose.quaternion",
            "unit norm",
        ),
        (lambda d, p: d["objects"][0].update(risk_level=7), "objects[0].risk_level", "unknown risk level"),
        (lambda d, p: (p / "meshes" / "scanned_0.obj").unlink(), "objects[5].shapes[0].file", "does not exist"),
        (
            lambda d, p: d["statics"][0]["shapes"][0].update(kind="cone"),
            "statics[0].shapes[0].kind",
            "unknown shape kind",
        ),
        (lambda d, p: d.update(q_start=[0.0] * 6), "q_start", "expected 7 numbers"),
        (lambda d, p: d["goal"].update(target="ghost"), "goal.target", "no movable object named 'ghost'"),
        (lambda d, p: d.update(version=99), "version", "unsupported version"),
        (lambda d, p: d["objects"][0].update(never_disturb="yes"), "objects[0].never_disturb", "true or false"),
        (lambda d, p: d["objects"][0].update(mass=-1.0), "objects[0].mass", "> 0"),
    ],
)
def test_malformed_files_name_the_problem(tmp_path, mutate, field, words):
    path = _corrupt(tmp_path, mutate)
    with pytest.raises(SceneFormatError) as e:
        load_scene(path)
    assert e.value.field == field
    assert words in str(e.value)
    assert "scene.json" in str(e.value)


def test_truncated_file(tmp_path):
    s = rich_scene()
    save_scene(s, tmp_path / "sc")
    f = tmp_path / "sc" / "scene.json"
    f.write_text(f.read_text()[:200])
    with pytest.raises(SceneFormatError, match="not valid JSON"):
        load_scene(tmp_path / "sc")
    shutil.rmtree(tmp_path / "sc")
    with pytest.raises(SceneFormatError, match="no such scene file"):
        load_scene(tmp_path / "sc")


def test_arrangement_key_is_canonical_and_fine():
    p = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    q = np.array([[1.0, 0, 0, 0], yaw_quat(0.5)])
    a = Arrangement(p, q)
    assert Arrangement(p + 1e-9, -q) == a  # jitter far below the quantum and q ~ -q
    assert hash(Arrangement(p + 1e-9, -q)) == hash(a)
    moved = p.copy()
    moved[1, 0] += 5e-6  # far below the 1 cm tolerance, still a different arrangement
    assert Arrangement(moved, q) != a
    dp, dr = Arrangement(moved, q).deviation(a)
    assert dp[1] == pytest.approx(5e-6) and dr.max() < 1e-7


def test_goal_and_duplicate_names():
    s = tabletop(seed=0, n_objects=2)
    assert s.goal == Goal.at_object(s.objects[0].name)
    with pytest.raises(ValueError, match="duplicate"):
        Scene("x", [], [s.objects[0], s.objects[0]], s.q_start, s.goal)
