"""Build components by name, timm-style: `create("tracker", "mpc", horizon=20)`.

Two ways in, one lookup: `@register(kind, name)` in-process, and Python entry points in the group
`hybridnav.<kind>s` (built-ins use these too), so an outside package adds a component by
declaring an entry point, with no change here.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any, TypeVar

from hybridnav.errors import HybridnavError
from hybridnav.schema import check_params

KINDS: dict[str, str] = {
    "world": "hybridnav.worlds",
    "dataset": "hybridnav.datasets",
    "local_model": "hybridnav.local_models",
    "global_model": "hybridnav.global_models",
    "global_planner": "hybridnav.global_planners",
    "selector": "hybridnav.selectors",
    "tracker": "hybridnav.trackers",
}

F = TypeVar("F", bound=Callable[..., Any])
_registered: dict[str, dict[str, Callable[..., Any]]] = {kind: {} for kind in KINDS}


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise HybridnavError(f"unknown component kind '{kind}'; kinds are: {', '.join(KINDS)}")


def register(kind: str, name: str) -> Callable[[F], F]:
    """Decorator: make `factory` buildable as `create(kind, name, ...)` in this process."""
    _check_kind(kind)

    def deco(factory: F) -> F:
        ep = _entry_points(kind).get(name)
        target = f"{getattr(factory, '__module__', '')}:{getattr(factory, '__qualname__', '')}"
        if ep is not None and ep.value.replace(" ", "") != target:
            # Replaced in place, `mpc` would quietly mean the plugin's tracker in every experiment file.
            source = f"package {ep.dist.name}" if getattr(ep, "dist", None) else "an installed package"
            raise HybridnavError(
                f"register({kind!r}, {name!r}) for {target}: '{name}' is already the {kind} {ep.value} from "
                f"{source}; register it under another name"
            )
        _registered[kind][name] = factory
        return factory

    return deco


def _entry_points(kind: str) -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=KINDS[kind])}


def names(kind: str) -> list[str]:
    """Every name buildable for `kind`, in-process and from entry points."""
    _check_kind(kind)
    return sorted(set(_registered[kind]) | set(_entry_points(kind)))


def get(kind: str, name: str) -> Callable[..., Any]:
    """The factory behind a name; unknown names fail listing the known ones."""
    _check_kind(kind)
    if name in _registered[kind]:
        return _registered[kind][name]
    eps = _entry_points(kind)
    if name not in eps:
        known = ", ".join(names(kind)) or "none"
        raise HybridnavError(f"unknown {kind} '{name}'; registered {kind} names: {known}")
    try:
        factory = eps[name].load()
    except Exception as exc:  # whatever the plugin's import raised is the plugin's problem, told in one line
        raise load_error(eps[name], exc) from exc
    _registered[kind][name] = factory
    return factory


def load_error(ep: Any, exc: BaseException) -> HybridnavError:
    """The line for an entry point that does not load: which one, from which package, and why."""
    dist = f"package {ep.dist.name} {ep.dist.version}" if getattr(ep, "dist", None) else "an unknown package"
    cause = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return HybridnavError(
        f"entry point '{ep.name}' in group {ep.group} ({ep.value}, from {dist}) failed to load: {cause}; "
        f"fix or uninstall that package"
    )


def create(kind: str, name: str, **params: Any) -> Any:
    """Build a component; parameters are checked against the factory's signature first."""
    factory = get(kind, name)
    check_params(factory, params, where=f"{kind} '{name}'")
    return factory(**params)
