"""The benchmark instances: the verified layout seeds of each family, and the scene of instance i.

Instance ``i`` of a family is the ``i``-th layout seed, counting from 0, that passes the
method-independent checks of :mod:`experiments.instances` (the scene rests, the goal has a
collision-free IK solution, the instance needs contact). The accepted seeds, with every rejected
seed and why, ship in ``casco_robot/instances.json`` (written by ``casco-robot bench select``); this
module only reads it, so the demo, the examples and the experiments draw the same scenes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from casco_robot.errors import CascoError
from casco_robot.jsondoc import read_json_document
from casco_robot.scenarios import FAMILIES
from casco_robot.scene import Scene

TABLE_PATH = Path(__file__).with_name("instances.json")
TABLE_FORMAT = "casco-instances"
TABLE_VERSION = 1


class InstanceError(CascoError):
    """An instance index the shipped table does not cover, or a malformed table."""


def _table_error(file: str, field: str, problem: str) -> InstanceError:
    return InstanceError(f"{file}: field '{field}': {problem}" if field else f"{file}: {problem}")


def load_table(path: Path = TABLE_PATH) -> dict[str, Any]:
    """The instance table, validated (names the file and the field that is wrong)."""
    doc, bad = read_json_document(
        path, TABLE_FORMAT, TABLE_VERSION, "no instance table; create it with `casco-robot bench select`", _table_error
    )
    fams = doc.get("families")
    if not isinstance(fams, dict):
        raise bad("families", "must be an object")
    for name, entry in fams.items():
        layouts = entry.get("layouts") if isinstance(entry, dict) else None
        if not isinstance(layouts, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in layouts
        ):
            raise bad(f"families.{name}.layouts", "must be a list of non-negative integers")
    return doc


def layout_seed(family: str, instance: int, table: dict[str, Any] | None = None) -> int:
    """The layout seed of benchmark instance ``instance`` of ``family``."""
    if family not in FAMILIES:
        raise InstanceError(f"unknown family {family!r}; families are {sorted(FAMILIES)}")
    doc = table if table is not None else load_table()
    layouts = doc["families"].get(family, {}).get("layouts", [])
    if not 0 <= int(instance) < len(layouts):
        raise InstanceError(
            f"{family} instance {instance}: the instance table has {len(layouts)} verified {family} instances "
            f"(0..{len(layouts) - 1}); extend it with `casco-robot bench select --family {family} --count {int(instance) + 1}`"
        )
    return int(layouts[int(instance)])


def benchmark_instance(family: str, instance: int, table: dict[str, Any] | None = None) -> Scene:
    """Benchmark instance ``instance`` of ``family`` (a Scene), through the verified table."""
    seed = layout_seed(family, instance, table)
    scene = FAMILIES[family](seed)
    scene.metadata["instance"] = int(instance)
    return scene
