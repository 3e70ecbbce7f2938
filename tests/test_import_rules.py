"""Layering: an observation goes world → stack → model → selector → tracker → command, never back up.

Read from the source with ast (every import, lazy ones included, followed transitively through the
repository's own modules), so a rule breaks in this test, not in a robot's environment. A module named in a
string and loaded at run time ("hybridnav.models.gbpm:GBPM", importlib.import_module("…")) counts as an import:
it is one, only hidden from the import statements.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {
    "hybridnav.eval": "eval",
    "hybridnav.planners": "planners",
    "hybridnav.baselines": "baselines",
    "hybridnav": "hybridnav",
}


def _source(module: str) -> Path | None:
    """The file of a repository module, or None for anything else (numpy, torch, …)."""
    for prefix, folder in FOLDERS.items():
        if module == prefix or module.startswith(prefix + "."):
            base = (
                ROOT / folder / Path(*module[len(prefix) :].lstrip(".").split("."))
                if module != prefix
                else ROOT / folder
            )
            for path in (base.with_suffix(".py"), base / "__init__.py"):
                if path.is_file():
                    return path
    return None


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    top = {"eval": "hybridnav.eval", "planners": "hybridnav.planners", "baselines": "hybridnav.baselines"}
    return ".".join([top.get(parts[0], parts[0]), *parts[1:]])


_BY_STRING = re.compile(r"(hybridnav(?:\.\w+)+):\w+")  # an entry-point style "module:attribute"


def _string_loads(node: ast.AST) -> list[str]:
    """Repository modules that `node` names in a string to load at run time."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str) and (m := _BY_STRING.fullmatch(node.value)):
        return [m.group(1)]
    if (
        isinstance(node, ast.Call)
        and (getattr(node.func, "attr", None) or getattr(node.func, "id", None)) in ("import_module", "__import__")
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and isinstance(node.args[0].value, str)
    ):
        return [node.args[0].value]
    return []


@cache
def direct_imports(module: str) -> frozenset[str]:
    path = _source(module)
    if path is None:
        return frozenset()
    names: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names if _source(f"{base}.{a.name}"))
        names.update(m for m in _string_loads(node) if _source(m))
    return frozenset(names)


def reachable(module: str) -> set[str]:
    """Every module `module` imports, directly or through the repository's own modules."""
    seen, todo = set(), [module]
    while todo:
        for name in direct_imports(todo.pop()):
            parents = [".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 2)]
            for mod in parents:
                if mod not in seen:
                    seen.add(mod)
                    todo.append(mod)
    return seen


def _modules(folder: str) -> list[str]:
    return sorted(_module(p) for p in (ROOT / folder).rglob("*.py"))


def _forbidden(found: set[str], prefixes: tuple[str, ...]) -> list[str]:
    return sorted(m for m in found if any(m == p or m.startswith(p + ".") for p in prefixes))


# Entry points at the top, like the CLI: `hybridnav.gym` registers the Gymnasium environments by the name of
# their class in eval/, so that `import hybridnav.gym` is all a Gymnasium user writes. Nothing may import them.
ENTRY_MODULES = ("hybridnav.gym",)


def _core_modules() -> list[str]:
    """The core: hybridnav's own top-level modules (types, interfaces, registry, cost map, …) and bev/."""
    top = sorted(_module(p) for p in (ROOT / "hybridnav").glob("*.py"))
    return [m for m in top if m not in ENTRY_MODULES] + _modules("hybridnav/bev")


ABOVE_COMPONENTS = (
    "hybridnav.cli",
    "hybridnav.reproduce",
    "hybridnav.eval",
    "hybridnav.nav",
    "hybridnav.train",
    "hybridnav.sim",
)
# Layers run one way: cli → reproduce → eval → nav → models, baselines, planners, control → the core. Each row names a
# layer and what it may never reach, directly or through another module.
RULES = {
    "core": (
        _core_modules(),
        (
            *ABOVE_COMPONENTS,
            "hybridnav.models",
            "hybridnav.baselines",
            "hybridnav.planners",
            "hybridnav.control",
            "hybridnav.data",
        ),
    ),
    "nav": (
        _modules("hybridnav/nav"),
        (
            "hybridnav.cli",
            "hybridnav.reproduce",
            "hybridnav.eval",
            "hybridnav.train",
            "hybridnav.sim",
            "hybridnav.models",
            "hybridnav.baselines",
            "hybridnav.planners",
        ),
    ),
    "models": (_modules("hybridnav/models"), (*ABOVE_COMPONENTS, "hybridnav.baselines", "hybridnav.planners")),
    "baselines": (_modules("baselines"), (*ABOVE_COMPONENTS, "hybridnav.planners")),
    "planners": (_modules("planners"), (*ABOVE_COMPONENTS, "hybridnav.models", "hybridnav.baselines")),
    "control": (
        _modules("hybridnav/control"),
        (*ABOVE_COMPONENTS, "hybridnav.models", "hybridnav.baselines", "hybridnav.planners"),
    ),
    "sim": (
        _modules("hybridnav/sim"),
        (
            "hybridnav.cli",
            "hybridnav.reproduce",
            "hybridnav.eval",
            "hybridnav.nav",
            "hybridnav.train",
            "hybridnav.models",
            "hybridnav.baselines",
        ),
    ),
    "data": (
        _modules("hybridnav/data"),
        (*ABOVE_COMPONENTS, "hybridnav.models", "hybridnav.baselines", "hybridnav.planners"),
    ),
    "pretrained": (
        _modules("hybridnav/pretrained"),
        (*ABOVE_COMPONENTS, "hybridnav.models", "hybridnav.baselines", "hybridnav.planners", "hybridnav.data"),
    ),
    "train": (
        _modules("hybridnav/train"),
        ("hybridnav.cli", "hybridnav.reproduce", "hybridnav.eval", "hybridnav.nav", "hybridnav.sim"),
    ),
    "eval": (_modules("eval"), ("hybridnav.cli", "hybridnav.reproduce")),
    # The pipeline runs the library's steps in order; it never reaches back into the command line.
    "reproduce": (_modules("hybridnav/reproduce"), ("hybridnav.cli",)),
}
CASES = [(layer, module) for layer, (modules, _) in RULES.items() for module in modules]


@pytest.mark.parametrize(("layer", "module"), CASES, ids=[m for _, m in CASES])
def test_layers_import_one_way(layer: str, module: str):
    assert _forbidden(reachable(module), RULES[layer][1]) == []


def test_nothing_imports_the_top_level_folder_names():
    """eval, planners and baselines exist only as hybridnav.eval, hybridnav.planners, hybridnav.baselines."""
    offenders = []
    for folder in ("hybridnav", "eval", "planners", "baselines", "tests", "benchmarks", "docs"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module or ""]
                    if isinstance(node, ast.ImportFrom) and not node.level
                    else []
                )
                offenders += [
                    f"{path.relative_to(ROOT)}: {n}"
                    for n in names
                    if n.split(".")[0] in ("eval", "planners", "baselines")
                ]
    assert offenders == []


def test_the_rules_see_a_known_import():
    """Guards the checker itself: the stack does reach the core cost map, and the CLI the simulator."""
    assert "hybridnav.costmap" in reachable("hybridnav.nav.stack")
    assert "hybridnav.sim.world" in reachable("hybridnav.cli.world")


def _library_modules() -> list[str]:
    return [m for folder in ("hybridnav", "eval", "planners", "baselines") for m in _modules(folder)]


def test_no_import_cycles():
    """Not even through lazy imports: a cycle means two modules that cannot be understood apart."""
    mods = set(_library_modules())
    graph = {m: {d for d in direct_imports(m) if d in mods and d != m} for m in mods}
    for start in sorted(mods):
        stack, seen = [(start, [start])], set()
        while stack:
            node, trail = stack.pop()
            for nxt in graph[node]:
                assert nxt != start, f"import cycle: {' → '.join([*trail, nxt])}"
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, [*trail, nxt]))


def _package(module: str) -> str:
    """The unit a package-level cycle is counted between: a sub-package (hybridnav.models, hybridnav.eval.report),
    or for hybridnav's own top-level modules (the core, which every package uses) the module itself."""
    path = _source(module)
    assert path is not None, module
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    return module if package == "hybridnav" else package


def test_no_package_import_cycles():
    """Between packages too: checkpoint → pretrained → checkpoint through two modules is a cycle the module graph
    does not see, and it ties a resource package to the code that builds it."""
    mods = set(_library_modules())
    graph: dict[str, set[str]] = {}
    for m in mods:
        graph.setdefault(_package(m), set()).update(_package(d) for d in direct_imports(m) if d in mods)
    for start in sorted(graph):
        stack, seen = [(start, [start])], set()
        while stack:
            node, trail = stack.pop()
            for nxt in graph[node] - {node}:
                assert nxt != start, f"package import cycle: {' → '.join([*trail, nxt])}"
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, [*trail, nxt]))


def test_pretrained_is_a_leaf():
    """The shipped weights' package reads its manifest and nothing else: errors and io, no builder of its files."""
    ours = {d for m in _modules("hybridnav/pretrained") for d in direct_imports(m) if _source(d)}
    assert ours - {"hybridnav", "hybridnav.pretrained"} <= {"hybridnav.errors", "hybridnav.io"}


def test_the_rules_see_a_module_loaded_by_string():
    """Guards the string rule itself: a "module:attribute" string and import_module("…") are both imports."""
    tree = ast.parse('NETWORKS = {"gbpm": "hybridnav.models.gbpm:GBPM"}\nimportlib.import_module("hybridnav.sim")')
    assert sorted(m for node in ast.walk(tree) for m in _string_loads(node)) == [
        "hybridnav.models.gbpm",
        "hybridnav.sim",
    ]


def test_argparse_lives_in_the_cli_package_only():
    users = [m for m in _library_modules() if "argparse" in direct_imports(m) and not m.startswith("hybridnav.cli.")]
    assert users == []


def test_one_place_sets_the_gl_backend():
    sets = re.compile(r'environ(\.setdefault\(|\[)\s*"MUJOCO_GL"')
    setters = [
        str(p.relative_to(ROOT))
        for folder in ("hybridnav", "eval", "planners", "baselines", "tests", "benchmarks")
        for p in (ROOT / folder).rglob("*.py")
        if sets.search(p.read_text(encoding="utf-8"))
    ]
    assert setters == ["hybridnav/gl.py"]


def test_no_library_module_imports_an_entry_point() -> None:
    users = [m for m in _library_modules() if any(e in direct_imports(m) for e in ENTRY_MODULES)]
    assert users == []


def test_the_cli_starts_without_torch() -> None:
    """Every command pays for the CLI's top-level imports, `--help` and a typo's one-line error too: torch, numba
    and the simulator load where a command's work starts, not when the parser is built."""
    import subprocess
    import sys

    heavy = "('torch', 'numba', 'mujoco')"
    probe = f"import sys, hybridnav.cli.main; print(','.join(m for m in {heavy} if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""
