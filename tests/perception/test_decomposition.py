"""CoACD in a subprocess with timeout, on-disk JSON cache by mesh hash, hull fallback; non-convex completion."""

import json

import mujoco
import numpy as np
import pytest

from casco_robot.scenarios import table_statics
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape
from casco_robot.world import World
from perception.decomposition import DecompositionOptions, convex_parts, mesh_key
from perception.reconstruction import ReconstructionOptions, voxel_surface
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.simcamera import SimulatedCamera


def _l_mesh():
    vox = np.zeros((10, 10, 4), bool)
    vox[:, :3] = True
    vox[:3, :] = True
    v, f = voxel_surface(vox)
    return v * 0.01, f, vox.sum() * 1e-6


def _hull_volume(v, f):
    import trimesh

    return trimesh.Trimesh(v, f, process=False).convex_hull.volume


def test_voxel_surface_is_closed_with_the_voxel_volume():
    import trimesh

    v, f, vol = _l_mesh()
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume == pytest.approx(vol)


def test_coacd_subprocess_splits_a_nonconvex_mesh_and_caches_it_by_hash(tmp_path):
    v, f, vol = _l_mesh()
    opts = DecompositionOptions(cache_dir=tmp_path, timeout=60.0)
    parts, info = convex_parts(v, f, opts)
    assert info.source == "coacd", info
    assert len(parts) >= 2
    # the parts cover the L, not its convex hull (which is ~1.6x larger)
    total = sum(_hull_volume(pv, pf) for pv, pf in parts)
    assert total == pytest.approx(vol, rel=0.1)
    assert _hull_volume(v, f) > 1.4 * vol
    entry = tmp_path / f"{mesh_key(v, f, opts.params)}.json"
    doc = json.loads(entry.read_text())
    assert doc["format"] == "casco-coacd-cache" and len(doc["parts"]) == len(parts)
    again, info2 = convex_parts(v, f, opts)
    assert info2.source == "cache"
    assert all(np.allclose(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(parts, again))
    # a different mesh is a different key
    assert mesh_key(v * 1.01, f, opts.params) != mesh_key(v, f, opts.params)


def test_timeout_crash_and_corrupted_cache_fall_back_or_recompute(tmp_path, monkeypatch):
    v, f, _ = _l_mesh()
    parts, info = convex_parts(v, f, DecompositionOptions(cache_dir=None, timeout=0.01))
    assert info.source == "hull" and "did not finish within 0.01 s" in info.note
    assert len(parts) == 1 and _hull_volume(*parts[0]) == pytest.approx(_hull_volume(v, f))
    # a worker that dies: hull, with the exit code
    import perception.decomposition as dec

    monkeypatch.setattr(dec, "WORKER_MODULE", "perception.no_such_worker")
    parts, info = convex_parts(v, f, DecompositionOptions(cache_dir=None, timeout=30.0))
    assert info.source == "hull" and "worker failed (exit code 1)" in info.note, info.note
    monkeypatch.undo()
    # a corrupted cache entry is recomputed, not trusted
    opts = DecompositionOptions(cache_dir=tmp_path, timeout=0.01)
    (tmp_path / f"{mesh_key(v, f, opts.params)}.json").write_text("{ truncated")
    with pytest.warns(dec.DecompositionCacheWarning, match="cannot be read"):
        _, info = convex_parts(v, f, opts)
    assert info.source == "hull"
    assert convex_parts(v, f, DecompositionOptions(enabled=False))[1].note == "CoACD disabled"


def test_nonconvex_object_is_completed_decomposed_and_rests_in_mujoco(tmp_path):
    bracket = MovableObject(
        "bracket",
        "bracket",
        [
            Shape.box((0.07, 0.015, 0.03), Pose.of((0.0, -0.055, 0.0))),
            Shape.box((0.015, 0.055, 0.03), Pose.of((0.055, 0.015, 0.0))),
        ],
        Pose.of((0.6, 0.0, 0.03)),
        0.3,
    )
    truth = Scene("bracket", table_statics(), [bracket], (0.0,) * 7, Goal.joints((0.0,) * 7))
    frame = SimulatedCamera(seed=2).render(truth)
    opts = SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(cache_dir=tmp_path))
    )
    r = build_scene(frame, opts)
    assert len(r.objects) == 1
    rec = r.objects[0]
    assert rec.kind == "decomposed", rec.note
    assert len(rec.shapes) >= 2
    assert rec.volume == pytest.approx(bracket.volume(), rel=0.3)
    assert abs(rec.height - 0.06) < 0.005
    again = build_scene(frame, opts)
    assert again.objects[0].kind == "decomposed" and len(again.objects[0].shapes) == len(rec.shapes)
    world = World(r.scene)
    d = world.make_data()
    x0 = world.get_arrangement(d)
    for _ in range(int(1.0 / world.model.opt.timestep)):
        mujoco.mj_step(world.model, d)
    assert world.get_arrangement(d).deviation(x0)[0].max() < 0.005
