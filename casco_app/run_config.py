"""One typed configuration of a run, read from one TOML document.

``RunConfig`` holds every option object a run uses, each once: the pipeline's (robot, planner,
executor, perception, tracking, target, ...), the backends' and the demo's. In the document each
option object is a table named by its field, nested options are sub-tables
(``[planner.rollout]``, ``[planner.roadmap.goals]``), and the pipeline's own option objects
stand at the top (``[robot]``, ``[planner]``, not ``[pipeline.planner]``); ``[pipeline]`` holds
the pipeline's scalar settings. ``casco-robot config`` prints the whole document with its
defaults; command-line flags override a file through :meth:`RunConfig.set`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from casco_app.config import fill, fill_tree, load_toml, sub_tables, table_lines
from casco_app.pipeline import PipelineOptions
from casco_robot.errors import CascoError, ConfigError
from casco_robot.robot_settings import decided_fields, from_robot
from execution.franka_backend import FrankaOptions
from execution.sim_backend import SimOptions

# Tables of the first layout (before the tables nested): a file that still uses them is told where they went.
MOVED_TABLES = {"roadmap": "planner.roadmap", "rollout": "planner.rollout", "search": "planner.search"}


@dataclass
class DemoOptions:
    """The embedded demo's scene: the tabletop family's ``seed`` with ``objects`` movable objects."""

    seed: int = 3  # seed 0 merged two touching mugs once; perceived correctly, its target has no plan at N = 1200
    objects: int = 6

    def validate(self) -> None:
        """ConfigError naming the field that is out of range."""
        if self.objects < 1:
            raise ConfigError(f"objects must be an integer >= 1, got {self.objects!r}")
        if self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")


@dataclass
class RunConfig:
    """Every option of a run: ``pipeline`` (what ``run_pipeline`` takes: robot, planner, executor,
    perception, target, ...), the simulated and Franka backends' options, and the demo scene."""

    pipeline: PipelineOptions = field(default_factory=PipelineOptions)
    sim: SimOptions = field(default_factory=SimOptions)
    franka: FrankaOptions = field(default_factory=FrankaOptions)
    demo: DemoOptions = field(default_factory=DemoOptions)

    def __post_init__(self) -> None:
        # the backends take the robot section's settle rule and force limit (the pipeline's planner
        # and executor take theirs in PipelineOptions)
        self.sim = from_robot(self.pipeline.robot, self.sim, "sim")
        self.franka = from_robot(self.pipeline.robot, self.franka, "franka")

    def tables(self) -> dict[str, Any]:
        """The document's top-level tables: table name -> option object."""
        out: dict[str, Any] = dict(sub_tables(self.pipeline))
        out["pipeline"] = self.pipeline
        out.update({k: v for k, v in sub_tables(self) if k != "pipeline"})
        return out

    def all_tables(self) -> dict[str, Any]:
        """Every table of the document, sub-tables included: dotted name -> option object."""
        out: dict[str, Any] = {}

        def add(name: str, obj: Any) -> None:
            out[name] = obj
            for key, sub in sub_tables(obj):
                if name != "pipeline":
                    add(f"{name}.{key}", sub)

        for name, obj in self.tables().items():
            add(name, obj)
        return out

    def _path(self, table: str) -> tuple[str, ...]:
        return ("pipeline", table) if table in dict(sub_tables(self.pipeline)) else (table,)

    def with_table(self, table: str, values: dict[str, Any], where: str = "") -> RunConfig:
        """A copy with TOML table ``table`` (its sub-tables included) applied and validated."""
        path = self._path(table)
        if table == "pipeline":
            path = ("pipeline",)
            nested = {k for k, _ in sub_tables(self.pipeline)}
            inside = sorted(set(values) & nested)
            if inside:
                raise ConfigError(f"{where}[pipeline]: {inside} are tables of their own ([{inside[0]}])")
        _refuse_decided(values, table, where)
        obj = _get(self, path)
        try:
            new = fill_tree(obj, values, table)
        except ConfigError as e:
            raise ConfigError(f"{where}{e}") from None
        return _replace_at(self, path, new)

    def set(self, dotted: str, value: Any, flag: str = "") -> RunConfig:
        """A copy with one value set: ``dotted`` is ``table.field`` or ``table.sub.field``
        (``"planner.search.time_budget_s"``), checked like a file's value; errors name ``flag``."""
        *tables, key = dotted.split(".")
        if key in decided_fields(".".join(tables)):
            raise ConfigError(
                f"{flag or dotted}: set by the robot section ([robot] {decided_fields('.'.join(tables))[key]})"
            )
        top, *rest = tables
        path = (*self._path(top), *rest)
        obj = _get(self, path)
        try:
            new = fill(type(obj), {key: value}, ".".join(tables), base=obj)
        except ConfigError as e:
            if flag:
                raise ConfigError(f"{flag}: {str(e).split(': ', 1)[-1]}") from None
            raise
        return _replace_at(self, path, new)

    def to_toml(self) -> str:
        """The whole document, every table with its current values."""
        lines: list[str] = []
        for name, obj in self.tables().items():
            lines.extend(table_lines(obj, name, _decided) if name != "pipeline" else _own_lines(obj))
        return "\n".join(lines)


def _decided(table: str) -> Iterable[str]:
    return decided_fields(table)


def _refuse_decided(values: dict[str, Any], table: str, where: str) -> None:
    """ConfigError for a value of ``table`` (or its sub-tables) that the robot section decides."""
    for key, value in values.items():
        if isinstance(value, dict):
            _refuse_decided(value, f"{table}.{key}", where)
        elif key in decided_fields(table):
            raise ConfigError(
                f"{where}[{table}] {key}: set it as [robot] {decided_fields(table)[key]} (one value for the "
                "planner's rollouts, the executor and the backends)"
            )


def _own_lines(obj: Any) -> list[str]:
    """[pipeline]: the pipeline's scalars only (its option objects are top-level tables)."""
    lines = table_lines(obj, "pipeline")
    end = lines.index("")
    return lines[: end + 1]


def _get(root: Any, path: tuple[str, ...]) -> Any:
    obj = root
    for name in path:
        obj = getattr(obj, name)
    return obj


def _replace_at(root: Any, path: tuple[str, ...], new: Any) -> Any:
    """``root`` with the object at ``path`` replaced by ``new`` (each parent copied, re-validated)."""
    if not path:
        return new
    head, *rest = path
    child = _replace_at(getattr(root, head), tuple(rest), new)
    try:
        return dataclasses.replace(root, **{head: child})
    except CascoError as e:
        raise ConfigError(str(e)) from None


def load_config(path: str | Path | None) -> RunConfig:
    """The defaults overridden by the TOML file at ``path`` (None: defaults); ConfigError names the
    file, the table and the key that is unknown or wrong."""
    cfg = RunConfig()
    if not path:
        return cfg
    doc = load_toml(path)
    known = cfg.tables()
    for name, values in doc.items():
        if name in MOVED_TABLES:
            raise ConfigError(f"{path}: table [{name}] is now [{MOVED_TABLES[name]}] (see `casco-robot config`)")
        if name not in known:
            raise ConfigError(f"{path}: unknown table [{name}]; tables are {sorted(known)}")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [{name}] must be a table")
        cfg = cfg.with_table(name, values, where=f"{path}: ")
    return cfg
