"""TOML documents onto trees of option dataclasses, and back.

An option dataclass is a TOML table; a field whose value is itself an option dataclass is a
sub-table (``[planner.rollout]``). Values are checked against the fields' types, unknown keys
are errors that list the valid ones, and after a table is filled its object's own ``validate()``
runs (each value is checked once, where its option is defined), the error named by table. A
field whose type has no TOML form (a callable, an array, a scene value such as a Pose) belongs to
code, not to files: it is neither read nor printed.
"""

from __future__ import annotations

import codecs
import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from casco_robot.errors import CascoError, ConfigError

T = TypeVar("T")

_SCALARS = (bool, int, float, str)


def read_text(path: str | Path, what: str = "file") -> str:
    """The text of ``path``: UTF-8 (a byte-order mark is dropped) or UTF-16 with its mark (what a
    Windows shell's ``>`` writes); ConfigError naming the file when it is missing, a folder, or
    neither."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what} {p} is a folder, not a file")
    if not p.is_file():
        raise ConfigError(f"{what} {p} does not exist")
    raw = p.read_bytes()
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return raw.decode("utf-16")
        except UnicodeDecodeError as e:
            raise ConfigError(f"{p}: not valid UTF-16 text at byte {e.start}; save it as UTF-8") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}); save it as UTF-8"
        ) from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """The TOML document at ``path``; ConfigError if it is missing, not text, or not valid TOML."""
    text = read_text(path, "configuration file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


def _optional(tp: Any) -> Any | None:
    """``X`` of ``X | None``, else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        given = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(given) == 1 and len(typing.get_args(tp)) == 2:
            return given[0]
    return None


def has_toml_form(tp: Any) -> bool:
    """Whether values of type ``tp`` can be written in a TOML file (scalars, literals, paths, lists
    of those, string-keyed tables of numbers, and optional ones)."""
    inner = _optional(tp)
    if inner is not None:
        return has_toml_form(inner)
    if tp in _SCALARS or tp is Path:
        return True
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return True
    if origin in (tuple, list):
        return all(a is Ellipsis or has_toml_form(a) for a in typing.get_args(tp))
    if origin is dict:
        key, value = typing.get_args(tp)
        return key is str and value in _SCALARS
    return False


def is_table(tp: Any) -> bool:
    """Whether a field of type ``tp`` is a sub-table: an option dataclass (not optional). Frozen
    dataclasses (a Pose, a Goal) are values of the scene, set by code, not tables of a file."""
    if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
        return False
    params = getattr(tp, "__dataclass_params__", None)
    return not (params is not None and params.frozen)


def _check_type(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is typing.Any:
        return value
    inner = _optional(tp)
    if inner is not None:
        return None if value is None else _check_type(value, inner, where)
    if origin in (typing.Union, types.UnionType):
        for alt in typing.get_args(tp):
            try:
                return _check_type(value, alt, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} is not a {tp}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            return tuple(_check_type(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else typing.Any
        seq = [_check_type(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        _, item = typing.get_args(tp)
        return {str(k): _check_type(v, item, f"{where}.{k}") for k, v in value.items()}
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
    if tp is str or tp is Path:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return Path(value) if tp is Path else value
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: {value!r} is not one of {list(typing.get_args(tp))}")
        return value
    return value


def validated(obj: T, where: str) -> T:
    """``obj`` after its own ``validate()`` (if it has one), its error named by ``where``."""
    check = getattr(obj, "validate", None)
    if callable(check):
        try:
            check()
        except ConfigError as e:
            raise ConfigError(f"{where} {e}") from None
        except CascoError as e:
            raise ConfigError(f"{where} {e}") from None
    return obj


def fill(cls: type[T], values: dict[str, Any] | None, section: str = "", base: T | None = None) -> T:
    """An instance of dataclass ``cls`` (from ``base`` or its defaults) with the scalar ``values``
    applied, checked, and validated. Sub-tables are left to the caller (``fill_tree``)."""
    values = values or {}
    name = section or cls.__name__
    hints = typing.get_type_hints(cls)
    keys = [f.name for f in dataclasses.fields(cls) if has_toml_form(hints[f.name])]  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(keys))
    if unknown:
        raise ConfigError(f"[{name}]: unknown key(s) {unknown}; valid keys are {keys}")
    checked = {k: _check_type(v, hints[k], f"[{name}].{k}") for k, v in values.items()}
    obj = base if base is not None else cls()
    try:
        obj = dataclasses.replace(obj, **checked)  # type: ignore[type-var]
    except CascoError as e:  # options that validate in __post_init__
        raise ConfigError(f"[{name}] {e}") from None
    return validated(obj, f"[{name}]")


def sub_tables(obj: Any) -> Iterator[tuple[str, Any]]:
    """(field name, value) of ``obj``'s fields that are sub-tables."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        if is_table(hints[f.name]):
            yield f.name, getattr(obj, f.name)


def fill_tree(obj: T, doc: dict[str, Any], section: str) -> T:
    """``obj`` with the table ``doc`` applied: its scalar keys to ``obj``, each sub-table to the
    matching sub-object, recursively; unknown keys and sub-tables are errors naming ``section``."""
    if not isinstance(doc, dict):
        raise ConfigError(f"[{section}] must be a table")
    tables = dict(sub_tables(obj))
    scalars = {k: v for k, v in doc.items() if k not in tables}
    nested = {k: v for k, v in doc.items() if k in tables}
    if any(isinstance(v, dict) for v in scalars.values()):
        hints = typing.get_type_hints(type(obj))
        bad = sorted(k for k, v in scalars.items() if isinstance(v, dict) and hints.get(k) is None)
        if bad:
            raise ConfigError(f"[{section}]: unknown table(s) {bad}; its tables are {sorted(tables)}")
    changes = {k: fill_tree(tables[k], v, f"{section}.{k}") for k, v in nested.items()}
    if changes:
        try:
            obj = dataclasses.replace(obj, **changes)  # type: ignore[type-var]
        except CascoError as e:
            raise ConfigError(f"[{section}] {e}") from None
    return fill(type(obj), scalars, section, base=obj)


def _fmt(v: Any) -> str | None:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (str, Path)):
        s = str(v)
        return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        items = [_fmt(x) for x in v]
        known = [x for x in items if x is not None]
        return "[" + ", ".join(known) + "]" if len(known) == len(items) else None
    if isinstance(v, dict):
        pairs = [f"{_fmt(str(k))} = {_fmt(x)}" for k, x in v.items()]
        return "{ " + ", ".join(pairs) + " }" if pairs else "{}"
    return None


def table_lines(obj: Any, name: str, skip: Callable[[str], Iterable[str]] | None = None) -> list[str]:
    """TOML lines of ``obj``'s table ``[name]`` and then of its sub-tables, recursively; ``skip(table)``
    names fields not to print (values another table decides)."""
    hints = typing.get_type_hints(type(obj))
    out = [f"[{name}]"]
    subs = []
    skipped = set(skip(name)) if skip is not None else set()
    for f in dataclasses.fields(obj):
        tp = hints[f.name]
        if f.name in skipped:
            continue
        raw = getattr(obj, f.name)
        if is_table(tp):
            subs.append((f.name, raw))
            continue
        if not has_toml_form(tp):
            continue
        v = _fmt(raw)
        if v is not None:
            out.append(f"{f.name} = {v}")
        elif raw is None:  # TOML has no null: an unset option is shown commented out
            out.append(f"# {f.name} = (unset)")
    out.append("")
    for key, sub in subs:
        out.extend(table_lines(sub, f"{name}.{key}", skip))
    return out


def to_toml(sections: dict[str, Any]) -> str:
    """TOML text of option dataclasses keyed by table name, sub-tables included."""
    lines: list[str] = []
    for name, obj in sections.items():
        lines.extend(table_lines(obj, name))
    return "\n".join(lines)


def section(doc: dict[str, Any], name: str) -> dict[str, Any]:
    """Table ``name`` of ``doc`` (empty if absent); ConfigError if it is not a table."""
    s = doc.get(name, {})
    if not isinstance(s, dict):
        raise ConfigError(f"[{name}] must be a table")
    return s
