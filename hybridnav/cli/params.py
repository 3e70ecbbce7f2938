"""KEY=VALUE command-line parameters, shared by every subcommand that passes settings to a component."""

from __future__ import annotations

import argparse
import math
import tomllib
from typing import Any


def key_value(text: str) -> tuple[str, Any]:
    """KEY=VALUE with VALUE parsed as a TOML value (so 60 is an int, 0.5 a float, true a bool, "x" a string)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"'{text}': expected KEY=VALUE, e.g. size_m=60")
    try:
        return key.strip(), tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key.strip(), value  # a bare word is a string


def _number(text: str, kind: type, low: float, strict: bool) -> Any:
    """An argparse `type`: a number at or above `low` (above, when strict). Checked here, not replaced: only an
    absent flag (None) means "the default", so `--epochs 0` is refused rather than read as unset."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
        ) from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    if not (value > low if strict else value >= low):
        bound = f"> {low:g}" if strict else f"≥ {low:g}"
        raise argparse.ArgumentTypeError(f"must be {bound}, got {text}; leave the flag out for its default")
    return value


def count(text: str) -> int:
    """An integer ≥ 1 (epochs, batch size, worlds, steps)."""
    return _number(text, int, 1, strict=False)


def count_or_zero(text: str) -> int:
    """An integer ≥ 0 (worker processes, where 0 runs in this process; an overlap)."""
    return _number(text, int, 0, strict=False)


def positive(text: str) -> float:
    """A finite number > 0 (a learning rate, a size in metres)."""
    return _number(text, float, 0.0, strict=True)


def finite(text: str) -> float:
    """Any finite number (a coordinate, a weight): `float` alone reads inf and nan, which then reach a JSON
    sidecar as the invalid `Infinity` or fail deep in a run."""
    return _number(text, float, -math.inf, strict=False)
