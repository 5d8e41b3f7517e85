"""The verified instance table: well formed, consistent with its own verdicts, and its first tabletop
instance really needs contact and is solved by CaSCo (re-verified from scratch)."""

import json

import pytest

from experiments.instances import TABLE_PATH, InstanceError, benchmark_instance, layout_seed, load_table, verify_layout
from experiments.scenarios import FAMILIES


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
    with pytest.raises(InstanceError, match=rf"shelf instance {n}: .*casco-robot bench select --family shelf --count {n + 1}"):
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


def test_first_tabletop_instance_passes_the_criterion_again(tmp_path):
    seed = layout_seed("tabletop", 0)
    v = verify_layout("tabletop", seed, cache_dir=str(tmp_path))
    assert v["accepted"], v
    assert v["status"] == "optimal" and v["risk"] > 0  # contact was needed and paid for


def test_a_rejected_layout_is_rejected_again(tmp_path):
    entry = load_table()["families"]["tabletop"]
    assert entry["rejected"], "the criterion rejected no tabletop layout: it would not be checking anything"
    seed, reason = next(iter(entry["rejected"].items()))
    v = verify_layout("tabletop", int(seed), cache_dir=str(tmp_path))
    assert not v["accepted"] and v["reason"] == reason
