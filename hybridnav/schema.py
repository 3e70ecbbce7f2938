"""One schema mechanism: the keys a factory takes, read from its signature and type hints.

Components (registry factories), agents, scenarios and the experiment header are all checked this
way, so each default lives once, in the signature or dataclass that uses it, and a typo or a wrong
type fails naming the key and what it takes. A key's range lives beside its default too, in its type
hint: `size_m: Annotated[float, Range(ge=20.0, le=5000.0, why="...")] = 200.0`, or one of the
aliases below (`Positive`, `Fraction`, `Count`, ...). Schema.check refuses a value outside it at
validation, and @checked makes a class's constructor refuse the same values, with the same message,
when it is built directly from Python. Non-finite numbers in a file are refused once, for the whole
file, by hybridnav.config.check_finite; here nan fails every bound.
"""

from __future__ import annotations

import dataclasses
import inspect
import operator
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import reduce, wraps
from numbers import Real
from pathlib import Path
from typing import Annotated, Any, TypeVar

from hybridnav.errors import HybridnavError

REQUIRED = inspect.Parameter.empty
C = TypeVar("C", bound=type)


@dataclass(frozen=True)
class Range:
    """Bounds of a numeric key; `why` says what a plausibility limit guards against (printed with it)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    why: str = ""

    def contains(self, value: float) -> bool:
        return (
            (self.ge is None or value >= self.ge)
            and (self.gt is None or value > self.gt)
            and (self.le is None or value <= self.le)
            and (self.lt is None or value < self.lt)
        )

    def describe(self) -> str:
        """The range in the words of the key reference and the errors: "in [0, 1]", "≥ 1", "> 0"."""
        lo = f"{'[' if self.ge is not None else '('}{_num(self.ge if self.ge is not None else self.gt)}"
        hi = f"{_num(self.le if self.le is not None else self.lt)}{']' if self.le is not None else ')'}"
        has_lo, has_hi = self.ge is not None or self.gt is not None, self.le is not None or self.lt is not None
        if has_lo and has_hi:
            text = f"in {lo}, {hi}"
        elif has_lo:
            text = f"≥ {_num(self.ge)}" if self.ge is not None else f"> {_num(self.gt)}"
        elif has_hi:
            text = f"≤ {_num(self.le)}" if self.le is not None else f"< {_num(self.lt)}"
        else:
            text = "any number"
        return f"{text} ({self.why})" if self.why else text


def _num(x: float | None) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


# The ranges most keys have; a key with a limit of its own writes Annotated[float, Range(...)] in place.
Positive = Annotated[float, Range(gt=0.0)]
NonNegative = Annotated[float, Range(ge=0.0)]
Fraction = Annotated[float, Range(ge=0.0, le=1.0)]
Count = Annotated[int, Range(ge=1)]
NonNegativeInt = Annotated[int, Range(ge=0)]
WidthMult = Annotated[float, Range(gt=0.0, le=4.0, why="a network's weights grow with its square")]
ImageSize = Annotated[int, Range(ge=8, le=2048, why="pixels: rendering and the local models' inputs grow with it")]


@dataclass(frozen=True)
class Key:
    """One accepted key: its type hint (without its range), default (REQUIRED when it has none) and range."""

    name: str
    type: Any = Any
    default: Any = REQUIRED
    ranges: tuple[tuple[Any, Range], ...] = ()  # (the type a value must have for it to apply, the range)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class Schema:
    """The keys a table accepts; `open` tables (a **kwargs factory) also take keys not listed."""

    keys: dict[str, Key]
    open: bool = False

    def check(self, table: Any, where: str) -> dict[str, Any]:
        """Fail on a non-table, unknown keys, wrong types and missing required keys; returns the table."""
        if not isinstance(table, dict):
            raise HybridnavError(f"{where}: expected a table, got {type(table).__name__}")
        for key, value in table.items():
            if key not in self.keys:
                if self.open:
                    continue
                raise HybridnavError(f"{where}: unknown key '{key}'; accepted keys: {', '.join(self.keys) or 'none'}")
            tp = self.keys[key].type
            if not matches(value, tp):
                raise HybridnavError(
                    f"{where}: key '{key}' must be {type_name(tp)}, got {type(value).__name__} {value!r}"
                )
        for key in self.keys.values():
            if key.required and key.name not in table:
                raise HybridnavError(f"{where}: missing required key '{key.name}' ({type_name(key.type)})")
        self.check_ranges(table, where)
        return table

    def check_ranges(self, values: dict[str, Any], where: str) -> None:
        """Refuse a number outside its key's range, naming the key, the range and why."""
        for name, value in values.items():
            key = self.keys.get(name)
            if key is None or not isinstance(value, Real) or isinstance(value, bool):
                continue
            for tp, bounds in key.ranges:
                if matches(value, tp) and not bounds.contains(value):
                    raise HybridnavError(f"{where}: key '{name}' must be {bounds.describe()}, got {value!r}")

    def without(self, *names: str) -> Schema:
        return Schema({k: v for k, v in self.keys.items() if k not in names}, self.open)


def schema_of(factory: Callable[..., Any]) -> Schema:
    """The keyword arguments of a function, a class's __init__ or a dataclass's fields."""
    try:
        hints = typing.get_type_hints(
            factory if dataclasses.is_dataclass(factory) else factory.__init__ if inspect.isclass(factory) else factory,
            include_extras=True,
        )
    except Exception:  # unresolvable forward refs: fall back to no type checks
        hints = {}
    if dataclasses.is_dataclass(factory):
        fields = [f for f in dataclasses.fields(factory) if f.init]
        keys = {f.name: _key(f.name, hints.get(f.name, Any), _field_default(f)) for f in fields}
        return Schema(keys)
    target = factory.__init__ if inspect.isclass(factory) else factory
    params = [
        p
        for n, p in inspect.signature(target).parameters.items()
        if n != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]
    var_kw = any(p.kind == p.VAR_KEYWORD for p in inspect.signature(target).parameters.values())
    return Schema({p.name: _key(p.name, hints.get(p.name, Any), p.default) for p in params}, open=var_kw)


def _key(name: str, hint: Any, default: Any) -> Key:
    """A Key from a type hint, with the Range of each Annotated part (a union may range only its int part)."""
    ranges: list[tuple[Any, Range]] = []

    def strip(tp: Any) -> Any:
        if typing.get_origin(tp) is Annotated:
            base, *meta = typing.get_args(tp)
            ranges.extend((base, m) for m in meta if isinstance(m, Range))
            return base
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            parts = [strip(a) for a in typing.get_args(tp)]
            return reduce(operator.or_, parts) if parts != list(typing.get_args(tp)) else tp
        return tp

    return Key(name, strip(hint), default, tuple(ranges))


def checked(cls: C) -> C:
    """Class decorator: the constructor refuses out-of-range values as an experiment file does.

    Only ranges are checked here (types are the file's concern; Python callers pass numpy numbers), so
    `MujocoOutdoorWorld(size_m=0)` fails with the message `[world] size_m = 0` gets at validation."""
    init = cls.__init__
    signature = inspect.signature(init)
    schema: list[Schema] = []  # built on first use: forward references resolve once every module is loaded

    @wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        if not schema:
            schema.append(schema_of(cls))
        schema[0].check_ranges(signature.bind(self, *args, **kwargs).arguments, cls.__name__)
        init(self, *args, **kwargs)

    cls.__init__ = __init__  # type: ignore[misc]
    return cls


def constructor_kwargs(frame_locals: dict[str, Any]) -> dict[str, Any]:
    """A constructor's arguments from its locals(), called first thing: what config() returns and a checkpoint
    saves, so that the model rebuilds from its config.json exactly as it was built."""
    return {k: v for k, v in frame_locals.items() if k not in ("self", "__class__")}


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return REQUIRED


def check_params(factory: Callable[..., Any], params: dict[str, Any], where: str) -> None:
    """Check keyword arguments for `factory` before calling it, naming the key and the fix."""
    schema_of(factory).check(params, where)


def type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def is_path(tp: Any) -> bool:
    """Whether a type hint admits a filesystem path (pathlib.Path anywhere in it)."""
    if tp is Path:
        return True
    return any(is_path(a) for a in typing.get_args(tp))


def matches(value: Any, tp: Any) -> bool:
    """Loose runtime check for the types config values can have (TOML scalars, lists, tables)."""
    if tp is Any or tp is REQUIRED:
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
    if origin in (list, tuple, Sequence) or tp in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return all(matches(v, args[0]) for v in value) if len(args) == 1 else True
    if origin is dict or tp is dict:
        return isinstance(value, dict)
    if isinstance(tp, type):
        return isinstance(value, tp)
    return True
