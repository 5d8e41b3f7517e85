"""The instance table: well formed, consistent with its own verdicts, re-verified from scratch, and each
method-independent check rejects what it names."""

import json

import numpy as np
import pytest

from casco_robot.instances import TABLE_PATH, InstanceError, benchmark_instance, layout_seed, load_table
from casco_robot.scenarios import FAMILIES
from experiments.instances import verify_layout, verify_scene


def test_shipped_table_covers_20_instances_per_family_in_seed_order():
    doc = load_table()
    for fam in FAMILIES:
        entry = doc["families"][fam]
        layouts = entry["layouts"]
        assert len(layouts) >= 20 and layouts == sorted(set(layouts))
        # every seed below the last accepted one is either accepted or rejected with a reason
        rejected = {int(s) for s in entry["rejected"]}
        assert rejected.isdisjoint(layouts) and set(range(layouts[-1] + 1)) == rejected | set(layouts)
        assert all(entry["rejected"].values())
        sc = benchmark_instance(fam, 3)
        assert sc.metadata["seed"] == layouts[3] and sc.metadata["instance"] == 3
        assert sc.arrangement().key == FAMILIES[fam](layouts[3]).arrangement().key


def test_out_of_range_instance_and_malformed_tables_are_named(tmp_path):
    n = len(load_table()["families"]["shelf"]["layouts"])
    with pytest.raises(
        InstanceError, match=rf"shelf instance {n}: .*casco-robot bench select --family shelf --count {n + 1}"
    ):
        layout_seed("shelf", n)
    with pytest.raises(InstanceError, match="unknown family"):
        layout_seed("kitchen", 0)
    bad = tmp_path / "instances.json"
    doc = json.loads(TABLE_PATH.read_text())
    doc["families"]["tabletop"]["layouts"] = [0, -1]
    bad.write_text(json.dumps(doc))
    with pytest.raises(InstanceError, match=r"families\.tabletop\.layouts"):
        load_table(bad)
    bad.write_text(json.dumps(doc | {"version": 7}))
    with pytest.raises(InstanceError, match="field 'version': unsupported version 7"):
        load_table(bad)
    bad.write_text("{not json")
    with pytest.raises(InstanceError, match="not valid JSON"):
        load_table(bad)
    with pytest.raises(InstanceError, match="no instance table"):
        load_table(tmp_path / "missing.json")


def test_first_instances_pass_the_criterion_again(tmp_path):
    for fam in FAMILIES:
        v = verify_layout(fam, layout_seed(fam, 0), cache_dir=str(tmp_path))
        assert v["accepted"], v
        assert v["rest_motion_m"] <= 0.005


def test_the_criterion_rejects_what_it_names(tmp_path):
    """Each check rejects a scene that fails it, and names why; none of them runs a planning method but Collision-Free."""
    scene = FAMILIES["tabletop"](layout_seed("tabletop", 0))
    lifted = scene
    o = lifted.objects[1]
    o.pose = type(o.pose).of(tuple(o.pose.position + np.array([0.0, 0.0, 0.05])), tuple(o.pose.quaternion))
    v = verify_scene(lifted, cache_dir=str(tmp_path))
    assert not v["accepted"] and v["reason"].startswith(f"not at rest: {o.name} moves")
    alone = FAMILIES["tabletop"](layout_seed("tabletop", 0))
    alone.objects = alone.objects[:1]  # the target alone: nothing stands in the way
    v = verify_scene(alone, cache_dir=str(tmp_path))
    assert not v["accepted"] and v["reason"] == "needs no contact: Collision-Free finds a path"
    far = FAMILIES["tabletop"](layout_seed("tabletop", 0))
    far.objects = far.objects[:1]
    t = far.objects[0]
    # on the table's far corner, 1.0 m from the base: beyond the Panda's reach
    t.pose = type(t.pose).of((0.90, 0.44, float(t.pose.position[2])), tuple(t.pose.quaternion))
    v = verify_scene(far, cache_dir=str(tmp_path))
    assert not v["accepted"] and v["reason"].startswith("goal: ")


def test_rejected_layouts_are_rejected_again(tmp_path):
    for fam in FAMILIES:
        for seed, reason in list(load_table()["families"][fam]["rejected"].items())[:1]:
            v = verify_layout(fam, int(seed), cache_dir=str(tmp_path))
            assert not v["accepted"] and v["reason"] == reason
