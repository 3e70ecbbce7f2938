"""Experiment files (TOML) and their validation, done before anything runs.

A component table names a registry entry and its parameters in one place:

    [tracker]
    name = "mpc"
    horizon = 20

Parameters are checked against the factory's signature and type hints, so a typo or a wrong
type fails with the file, the key and the expected type, not deep inside a run.
"""

from __future__ import annotations

import inspect
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from hybridnav.errors import HybridnavError


@dataclass(frozen=True)
class ComponentSpec:
    """A registry name plus the keyword arguments to build it with."""

    kind: str
    name: str
    params: dict[str, Any] = field(default_factory=dict)

    def build(self, **overrides: Any) -> Any:
        from hybridnav.registry import create

        return create(self.kind, self.name, **{**self.params, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.params}


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise HybridnavError(f"{path}: config file not found; pass the path of a .toml experiment file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise HybridnavError(f"{path}: not valid TOML ({exc}); fix the syntax at that position") from exc


def type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def matches(value: Any, tp: Any) -> bool:
    """Loose runtime check for the types config values can have (TOML scalars, lists, tables)."""
    if tp is Any or tp is inspect.Parameter.empty:
        return True
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(matches(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp in (str, Path):
        return isinstance(value, (str, Path))
    if origin in (list, tuple, typing.Sequence, getattr(typing, "Sequence")) or tp in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return all(matches(v, args[0]) for v in value) if len(args) == 1 else True
    if origin is dict or tp is dict:
        return isinstance(value, dict)
    if isinstance(tp, type):
        return isinstance(value, tp)
    return True


def _signature(factory: Callable[..., Any]) -> tuple[dict[str, inspect.Parameter], dict[str, Any], bool]:
    target = factory.__init__ if inspect.isclass(factory) else factory
    sig = inspect.signature(target)
    params = {n: p for n, p in sig.parameters.items() if n != "self" and p.kind not in (p.VAR_POSITIONAL,)}
    var_kw = any(p.kind == p.VAR_KEYWORD for p in params.values())
    params = {n: p for n, p in params.items() if p.kind != p.VAR_KEYWORD}
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # unresolvable forward refs: fall back to no type checks
        hints = {}
    return params, hints, var_kw


def check_params(factory: Callable[..., Any], params: dict[str, Any], where: str) -> None:
    """Fail on unknown keys, missing required keys and wrong types, naming the key and the fix."""
    accepted, hints, var_kw = _signature(factory)
    for key, value in params.items():
        if key not in accepted:
            if var_kw:
                continue
            raise HybridnavError(f"{where}: unknown key '{key}'; accepted keys: {', '.join(accepted) or 'none'}")
        tp = hints.get(key, Any)
        if not matches(value, tp):
            raise HybridnavError(f"{where}: key '{key}' must be {type_name(tp)}, got {type(value).__name__} {value!r}")
    for key, p in accepted.items():
        if p.default is p.empty and key not in params:
            raise HybridnavError(f"{where}: missing required key '{key}' ({type_name(hints.get(key, Any))})")


def check_table(table: Any, fields: dict[str, Any], where: str, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """Validate a plain config table against {key: type}; returns it for chaining."""
    if not isinstance(table, dict):
        raise HybridnavError(f"{where}: expected a table, got {type(table).__name__}")
    for key, value in table.items():
        if key not in fields:
            raise HybridnavError(f"{where}: unknown key '{key}'; accepted keys: {', '.join(fields)}")
        if not matches(value, fields[key]):
            raise HybridnavError(f"{where}: key '{key}' must be {type_name(fields[key])}, got {type(value).__name__} {value!r}")
    for key in required:
        if key not in table:
            raise HybridnavError(f"{where}: missing required key '{key}' ({type_name(fields[key])})")
    return table


def parse_component(kind: str, table: Any, where: str) -> ComponentSpec:
    """A `{name = ..., **params}` table → ComponentSpec, validated against the registry now."""
    from hybridnav.registry import get

    if isinstance(table, str):
        table = {"name": table}
    if not isinstance(table, dict) or not isinstance(table.get("name"), str):
        raise HybridnavError(f"{where}: expected a table with a string 'name' naming a registered {kind}")
    params = {k: v for k, v in table.items() if k != "name"}
    try:
        factory = get(kind, table["name"])
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc
    check_params(factory, params, where)
    return ComponentSpec(kind, table["name"], params)
