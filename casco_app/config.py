"""One TOML configuration file for the whole pipeline; sections fill the parts' option dataclasses.

Each section of the file (``[roadmap]``, ``[rollout]``, ``[search]``, ...) names fields of one
option dataclass. Values are checked against the dataclass's field types, unknown keys are
errors that list the valid ones, and command-line flags override the file. The documented
defaults are the dataclasses' own defaults; ``casco-robot config`` prints them.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from casco_robot.errors import ConfigError

T = TypeVar("T")


def load_toml(path: str | Path) -> dict[str, Any]:
    """The TOML document at ``path``; ConfigError if it is missing or not valid TOML."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"configuration file {p} does not exist")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None


def _check_type(value, tp, where: str):
    origin = typing.get_origin(tp)
    if tp is typing.Any:
        return value
    if origin in (typing.Union, types.UnionType):
        given = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is not None and len(given) == 1:  # an optional value: the specific complaint of its type
            return _check_type(value, given[0], where)
        for alt in typing.get_args(tp):
            try:
                return _check_type(value, alt, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} is not a {tp}")
    if tp is type(None):
        if value is None:
            return None
        raise ConfigError(f"{where}: expected none")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            return tuple(_check_type(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else typing.Any
        seq = [_check_type(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(seq) if origin is tuple else seq
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):  # TOML has nan and inf; no option means either
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value) + 0.0  # -0.0 is 0.0
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if typing.get_origin(tp) is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: {value!r} is not one of {list(typing.get_args(tp))}")
        return value
    return value


def fill(cls: type[T], values: dict[str, Any] | None, section: str = "", base: T | None = None) -> T:
    """An instance of dataclass ``cls`` (from ``base`` or its defaults) with ``values`` applied and checked."""
    values = values or {}
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"[{section or cls.__name__}]: unknown key(s) {unknown}; valid keys are {names}")
    checked = {k: _check_type(v, hints[k], f"[{section or cls.__name__}].{k}") for k, v in values.items()}
    obj = base if base is not None else cls()
    return dataclasses.replace(obj, **checked)


def section(doc: dict[str, Any], name: str) -> dict[str, Any]:
    """Table ``name`` of ``doc`` (empty if absent); ConfigError if it is not a table."""
    s = doc.get(name, {})
    if not isinstance(s, dict):
        raise ConfigError(f"[{name}] must be a table")
    return s


def to_toml(sections: dict[str, Any]) -> str:
    """TOML text of dataclass instances keyed by section name (for printing the defaults)."""

    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return None

    out = []
    for name, obj in sections.items():
        out.append(f"[{name}]")
        for f in dataclasses.fields(obj):
            raw = getattr(obj, f.name)
            v = fmt(raw)
            if v is not None:
                out.append(f"{f.name} = {v}")
            elif raw is None:  # TOML has no null: an unset option is shown commented out
                out.append(f"# {f.name} = (unset)")
        out.append("")
    return "\n".join(out)
