"""Which code ran an episode: a version and a source hash for every component it used, plugins included.

Without it a resumed sweep kept the episodes a plugin's old `propose()` produced beside new ones, and the
report could not tell. A component's identity is the version of the distribution that ships it (None for a
plugin loaded from a .py file) and the sha256 of the source file of each module that defines its class or a
base class from the same top-level package (LBPM's module and hybridnav.interfaces; a plugin's own module).
That is kept simple on purpose: it catches an edit to the component itself and to what it inherits, which
is what a plugin author changes, without hashing whole packages (any edit anywhere in hybridnav would then
refuse every resume). Helpers a component imports from other modules are covered only by the version.
"""

from __future__ import annotations

import hashlib
import sys
from functools import cache
from importlib.metadata import packages_distributions, version
from typing import Any

from hybridnav.config import ComponentSpec
from hybridnav.registry import get
from hybridnav.source_identity import module_hashes


@cache
def _version(top: str) -> str | None:
    dists = packages_distributions().get(top)
    return f"{dists[0]} {version(dists[0])}" if dists else None


def component_code(spec: ComponentSpec) -> dict[str, Any]:
    """{"name", "version", "modules": {module: sha256 of its source, 16 hex digits}} of one component."""
    factory = get(spec.kind, spec.name)
    return {"name": spec.name, "version": _version(factory.__module__.split(".")[0]), "modules": module_hashes(factory)}


def agent_code(components: dict[str, ComponentSpec | None]) -> dict[str, dict[str, Any]]:
    """Each role's code identity ("local_model", "world", ...); roles without a component are left out."""
    return {role: component_code(spec) for role, spec in components.items() if spec is not None}


def code_change(stored: dict[str, dict[str, Any]], now: dict[str, dict[str, Any]]) -> str | None:
    """What differs between a stored identity and the current code, in words; None when nothing does.

    Roles and names that differ are a configuration change, which the store's config hash reports."""
    for role, current in sorted(now.items()):
        old = stored.get(role)
        if not old or old.get("name") != current["name"]:
            continue
        what = f"{role} '{current['name']}'"
        for module in sorted({*old.get("modules", {}), *current["modules"]}):
            if old.get("modules", {}).get(module) != current["modules"].get(module):
                where = getattr(sys.modules.get(module), "__file__", None) or module
                return f"the code of {what} changed ({where})"
        if old.get("version") != current["version"]:
            return f"the version of {what} changed ({old.get('version')} → {current['version']})"
    return None


def short_hash(identity: dict[str, Any]) -> str:
    """One 12-digit hash of a component's module hashes, for a table cell."""
    text = ",".join(f"{m}={h}" for m, h in sorted(identity.get("modules", {}).items()))
    return hashlib.sha256(text.encode()).hexdigest()[:12]
