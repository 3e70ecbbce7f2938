"""Experiment files (TOML) and their component tables, validated before anything runs.

A component table names a registry entry and its parameters in one place:

    [tracker]
    name = "mpc"
    horizon = 20

Parameters are checked against the factory's signature and type hints (hybridnav.schema), so a
typo or a wrong type fails with the file, the key and the expected type, not deep inside a run.
Parameters whose type admits a pathlib.Path are filesystem paths: a relative one resolves against
the folder of the file it was written in.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.pretrained import is_pretrained
from hybridnav.registry import create, get
from hybridnav.schema import is_path, schema_of


@dataclass(frozen=True)
class ComponentSpec:
    """A registry name plus the keyword arguments to build it with."""

    kind: str
    name: str
    params: dict[str, Any] = field(default_factory=dict)

    def build(self, **overrides: Any) -> Any:
        return create(self.kind, self.name, **{**self.params, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.params}


def load_toml(path: str | Path, what: str = "experiment") -> dict[str, Any]:
    """A TOML file as a dict; `what` names the kind of file in the refusals (an experiment, a topics file)."""
    path = Path(path)
    if path.is_dir():
        raise HybridnavError(f"{path}: is a directory, not a config file; pass the .toml {what} file in it")
    if not path.is_file():
        raise HybridnavError(f"{path}: config file not found; pass the path of a .toml {what} file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise HybridnavError(f"{path}: not valid TOML ({exc}); fix the syntax at that position") from exc


def dump_toml(doc: dict[str, Any]) -> str:
    """An experiment's tables as TOML (tomli_w is not a dependency; an experiment needs only these kinds):
    scalars and inline tables under [table]s and [[arrays of tables]]. load_toml reads back the same doc."""
    head = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in doc.items() if not _is_table(v) and not _is_tables(v)]
    out = head
    for key, value in doc.items():
        for table in [value] if _is_table(value) else value if _is_tables(value) else []:
            out += ["", f"[{_toml_key(key)}]" if _is_table(value) else f"[[{_toml_key(key)}]]"]
            out += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(out).lstrip("\n") + "\n"


def _is_table(value: Any) -> bool:
    return isinstance(value, dict)


def _is_tables(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _toml_key(key: str) -> str:
    return key if key and all(c.isalnum() or c in "-_" for c in key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else "inf" if value > 0 else "-inf")
    if isinstance(value, (str, Path)):
        return json.dumps(str(value), ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"dump_toml: no TOML form for {type(value).__name__} {value!r}")


def check_finite(value: Any, where: str, key: str = "") -> None:
    """Refuse inf and nan anywhere in a parsed file: TOML allows them, but a time limit of inf only fails
    later, deep in a run (int(inf) raises OverflowError), and nan compares false with every bound."""
    if isinstance(value, float) and not math.isfinite(value):
        raise HybridnavError(f"{where}: key '{key}' is {value}; numbers must be finite, write a finite value")
    if isinstance(value, dict):
        for k, v in value.items():
            check_finite(v, where, f"{key}.{k}" if key else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            check_finite(v, where, f"{key}[{i}]")


def resolve_path(value: str, base: Path | None) -> str:
    """A path written in a file, absolute: relative ones are taken from `base` (the file's folder). A shipped
    checkpoint's name (`pretrained:lbpm`) is no path and stays as written."""
    if is_pretrained(value):
        return value
    path = Path(value).expanduser()
    try:
        return str(path if path.is_absolute() or base is None else (base / path).resolve())
    except (RuntimeError, OSError) as exc:  # Python 3.11 raises RuntimeError for a symlink loop
        raise HybridnavError(f"{value}: cannot resolve the path ({exc}); point it at a real file or folder") from exc


def parse_component(kind: str, table: Any, where: str, base: Path | None = None) -> ComponentSpec:
    """A `{name = ..., **params}` table (or a bare name) → ComponentSpec, validated against the registry now.

    base: folder that relative path parameters resolve against; None leaves them as written."""
    if isinstance(table, str):
        table = {"name": table}
    if not isinstance(table, dict) or not isinstance(table.get("name"), str):
        raise HybridnavError(f"{where}: expected a table with a string 'name' naming a registered {kind}")
    params = {k: v for k, v in table.items() if k != "name"}
    try:
        factory = get(kind, table["name"])
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc
    schema = schema_of(factory)
    schema.check(params, where)
    for key, value in params.items():
        if key in schema.keys and is_path(schema.keys[key].type) and isinstance(value, str) and value:
            params[key] = resolve_path(value, base)
    return ComponentSpec(kind, table["name"], params)
