"""Scene folders: every mesh and crop file belongs to one object (issue 31)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from casco_robot.scenarios import tabletop
from casco_robot.scene import MovableObject, Pose, Scene, Shape
from casco_robot.scene_file import load_scene, save_scene


def _box_mesh(hx: float, hy: float, hz: float) -> Shape:
    v = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6]])
    return Shape.mesh(v, np.concatenate([f, [[0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]]))


def _scene_with(names: list[str]) -> Scene:
    s = tabletop(seed=2, n_objects=2)
    crop = (np.arange(8 * 6 * 3) % 251).astype(np.uint8).reshape(8, 6, 3)
    for k, name in enumerate(names):
        size = (0.04, 0.035, 0.05) if k == 0 else (0.02, 0.02, 0.02)  # an 8x7x10 cm box, a 4 cm cube
        s.objects.append(
            MovableObject(
                name, "mug", [_box_mesh(*size)], Pose.of((0.4 + 0.1 * k, -0.3, 0.1)), 0.2, crop=(crop + k * 7) % 251
            )
        )
    return s


def test_objects_whose_names_sanitise_alike_keep_their_own_meshes_and_crops(tmp_path):
    s = _scene_with(["mug 1", "mug_1", "Mug_1", "mug/1"])
    save_scene(s, tmp_path / "sc")
    back = load_scene(tmp_path / "sc")
    assert back == s  # each object its own geometry: the 8x7x10 cm box is still that box
    ext = np.ptp(back.objects[-4].shapes[0].vertices, axis=0)
    assert np.allclose(ext, (0.08, 0.07, 0.10))
    doc = json.loads((tmp_path / "sc" / "scene.json").read_text())
    files = [sh["file"] for o in doc["objects"] + doc["statics"] for sh in o["shapes"] if sh["kind"] == "mesh"]
    crops = [o["crop"] for o in doc["objects"] if o["crop"]]
    for names in (files, crops):
        assert len({n.lower() for n in names}) == len(names), names  # distinct even on a case-blind disk
        assert all("/" not in Path(n).name and not n.startswith("/") for n in names)


def test_file_names_are_stable_across_saves(tmp_path):
    s = _scene_with(["mug 1", "mug_1"])
    save_scene(s, tmp_path / "a")
    save_scene(s, tmp_path / "b")
    a = json.loads((tmp_path / "a" / "scene.json").read_text())
    b = json.loads((tmp_path / "b" / "scene.json").read_text())
    assert a == b
    assert sorted(p.name for p in (tmp_path / "a" / "meshes").iterdir()) == sorted(
        p.name for p in (tmp_path / "b" / "meshes").iterdir()
    )
    # a plain name keeps its plain file name
    assert a["objects"][-1]["shapes"][0]["file"] == "meshes/mug_1_0.obj"
