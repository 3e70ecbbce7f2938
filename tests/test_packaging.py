"""The distribution claims one import name, and ships every package folder under it."""

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _folder(package: str, package_dir: dict[str, str]) -> Path:
    """Where setuptools takes `package` from: its longest mapped prefix, else the dotted path."""
    parts = package.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in package_dir:
            return ROOT / package_dir[prefix] / Path(*parts[n:])
    return ROOT / Path(*parts)


def test_every_package_folder_is_listed_and_maps_under_hybridnav():
    cfg = _setuptools()
    listed = set(cfg["packages"])
    assert all(p == "hybridnav" or p.startswith("hybridnav.") for p in listed)
    shipped = {_folder(p, cfg["package-dir"]).resolve() for p in listed}
    folders = {
        init.parent.resolve()
        for top in ("hybridnav", "eval", "planners", "baselines")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert folders == shipped, f"add to [tool.setuptools] packages: {sorted(map(str, folders - shipped))}"


def test_top_level_folders_are_not_importable_outside_the_repository(tmp_path):
    code = (
        "import importlib.util as u, hybridnav.eval, hybridnav.planners, hybridnav.baselines; "
        "print([n for n in ('eval', 'planners', 'baselines') if u.find_spec(n)])"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_experiment_configs_ship_as_package_data():
    from importlib.resources import files

    assert (files("hybridnav.eval") / "configs" / "reproduce-quick.toml").is_file()


def test_the_type_checker_lists_name_real_modules_once():
    """mypy silently accepts an override for a module that no longer exists, so a renamed module would leave the
    lists (and the count in docs/architecture.md) describing code that is gone."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    package_dir = cfg["tool"]["setuptools"]["package-dir"]
    ours = [m for o in cfg["tool"]["mypy"]["overrides"] for m in o["module"] if m.startswith("hybridnav")]
    assert len(ours) == len(set(ours)), "a module is in two mypy lists"
    missing = [
        m
        for m in ours
        if not (_folder(m, package_dir).with_suffix(".py").is_file() or _folder(m, package_dir).is_dir())
    ]
    assert missing == []
