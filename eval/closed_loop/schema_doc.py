"""docs/experiments.md, generated: every key of an experiment file with its type, default and meaning.

Read from the same schemas the loader checks (hybridnav.schema over the dataclasses in
hybridnav.eval.closed_loop.experiment and hybridnav.nav.config, and the built-in components' signatures), with
meanings from the dataclasses' attribute docstrings, so the reference cannot drift from the code:
tests/test_experiments_doc.py fails when the file differs from `hybridnav eval keys`.
"""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
import types
import typing
from importlib.metadata import distribution
from pathlib import Path
from typing import Any

from hybridnav.eval.closed_loop.experiment import (
    COMPONENT_KEYS,
    AgentSpec,
    ExperimentFile,
    ExperimentSettings,
    ScenarioSpec,
    agent_schema,
)
from hybridnav.eval.table import markdown_table
from hybridnav.nav.config import StackConfig
from hybridnav.nav.topomap import TopomapConfig
from hybridnav.registry import KINDS
from hybridnav.schema import REQUIRED, Schema, schema_of

EXPERIMENT_KINDS = ("world", "local_model", "global_model", "global_planner", "selector", "tracker")
SCALARS = {str: "string", int: "integer", float: "float", bool: "boolean", Path: "path", type(None): "none"}


def attribute_docs(cls: type) -> dict[str, str]:
    """The docstring written under each annotated attribute of a class (the attribute-docstring convention)."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, following in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def toml_type(tp: Any) -> str:
    """A type hint in the words of a TOML file: "float", "string or table", "array of strings"."""
    if tp is Any or tp is REQUIRED:
        return "any"
    if tp in SCALARS:
        return SCALARS[tp]
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(dict.fromkeys(toml_type(a) for a in args if a is not type(None)))
    if origin in (list, tuple) or tp in (list, tuple):
        return f"array of {toml_type(args[0])}s" if args and args[0] is not Ellipsis else "array"
    if origin is dict or tp is dict:
        return "table"
    return getattr(tp, "__name__", str(tp))


def toml_value(value: Any) -> str:
    if value is REQUIRED:
        return "required"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, (str, Path)):
        return f'"{value}"'
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }" if value else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def key_table(schema: Schema, docs: dict[str, str] | None = None) -> list[str]:
    columns = ["key", "type", "default", "range"] + (["meaning"] if docs is not None else [])
    rows = []
    for key in schema.keys.values():
        bounds = "; ".join(r.describe() for _, r in key.ranges)
        row = [f"`{key.name}`", toml_type(key.type), f"`{toml_value(key.default)}`", bounds]
        if docs is not None:
            row.append(docs.get(key.name, ""))
        rows.append(row)
    lines = markdown_table(columns, rows)
    if schema.open:
        lines.append("\nIt also accepts further keys of its own (a `**kwargs` factory).")
    return lines


def _summary(factory: Any) -> str:
    """The first paragraph of the factory's own docstring, else its module's: inspect.getdoc inherits a class's
    from its bases, so a plugin without one was described as "Base class for all neural network modules"."""
    own = vars(factory).get("__doc__") if isinstance(factory, type) else getattr(factory, "__doc__", None)
    doc = inspect.cleandoc(own) if own else inspect.getdoc(inspect.getmodule(factory)) or ""
    return " ".join(doc.split("\n\n")[0].split()) or "(no docstring)"


def components(kind: str) -> list[tuple[str, Any]]:
    """The components hybridnav itself ships for a kind (not plugins, not in-process registrations)."""
    eps = [ep for ep in distribution("hybridnav").entry_points if ep.group == KINDS[kind]]
    return [(ep.name, ep.load()) for ep in sorted(eps, key=lambda ep: ep.name)]


def plugin_components(kind: str) -> list[tuple[str, Any]]:
    """The components registered for a kind that hybridnav does not ship: other packages' entry points and
    in-process registrations (`[experiment] plugins` modules once imported)."""
    from hybridnav.registry import get, names

    shipped = {ep.name for ep in distribution("hybridnav").entry_points if ep.group == KINDS[kind]}
    return [(name, get(kind, name)) for name in names(kind) if name not in shipped]


def _component_sections(listing: Any) -> list[str]:
    out: list[str] = []
    for kind in EXPERIMENT_KINDS:
        found = listing(kind)
        if not found:
            continue
        out += ["", f"### {kind} components"]
        for name, factory in found:
            schema = schema_of(factory)
            out += [
                "",
                f"#### `{name}`",
                "",
                f"`{factory.__module__}.{factory.__qualname__}`: {_summary(factory)}",
                "",
                *(key_table(schema) if schema.keys else ["No parameters."]),
            ]
    return out


def plugin_reference() -> str:
    """`hybridnav eval keys --plugins`: the parameters of every installed plugin component, in the layout of
    docs/experiments.md's component sections (that file lists the built-ins only)."""
    out = [
        "# Plugin components: every key",
        "",
        "The parameters of each installed component that hybridnav does not ship, from its signature (the",
        "built-ins are in docs/experiments.md). `hybridnav plugins` lists every registered name.",
    ]
    sections = _component_sections(plugin_components)
    return "\n".join(out + (sections or ["", "No plugin components are installed."])) + "\n"


def experiment_reference() -> str:
    """The text of docs/experiments.md."""
    agent_docs = {**attribute_docs(AgentSpec), **attribute_docs(StackConfig), **attribute_docs(TopomapConfig)}
    out = [
        "# Experiment files: every key",
        "",
        "<!-- Generated by `hybridnav eval keys > docs/experiments.md` from the dataclasses in",
        "eval/closed_loop/experiment.py and hybridnav/nav/config.py and the built-in components' signatures;",
        "tests/test_experiments_doc.py fails when this file is out of date. Do not edit by hand. -->",
        "",
        "An experiment file is TOML (`hybridnav eval run FILE --out DIR`; examples in `eval/configs/`). Every",
        "table is checked before anything runs, against these types; a key not listed is an error, and so is",
        "a number that is not finite (`inf`, `nan`) or outside its key's range (the `range` column, declared",
        "beside the default in the type hint with hybridnav.schema.Range; a plausibility limit says in brackets",
        "what it guards against). Relative paths (a `checkpoint`, a plugin `.py` file, any parameter of type",
        "path) resolve against the folder of the experiment file itself, not the current directory.",
        "A learned local model (lbpm, gnm, viking, vint, nomad) needs a `checkpoint` unless the agent sets",
        "`random_init = true`.",
        "`hybridnav eval validate FILE` runs every check and runs nothing: each path must exist,",
        'and a `checkpoint` must hold the model its table names (`local_model = { name = "viking", checkpoint',
        "= ... }` refuses a GNM checkpoint). The resume guard of `--out` counts checkpoints and files by their",
        "content, not their path: moving a checkpoint and fixing its path resumes the same store.",
        "",
        "## Tables",
        "",
        *key_table(schema_of(ExperimentFile), attribute_docs(ExperimentFile)),
        "",
        "## `[experiment]`",
        "",
        *key_table(schema_of(ExperimentSettings), attribute_docs(ExperimentSettings)),
        "",
        "## `[world]`",
        "",
        'A world component: `name = "..."` and that world\'s parameters ([world components](#world-components)).',
        "",
        "## `[[agents]]`",
        "",
        "The components (" + ", ".join(f"`{k}`" for k in COMPONENT_KEYS) + ") are a registered name or a table",
        '`{ name = "...", parameter = value, ... }` with that component\'s parameters',
        "([components](#components)); the other keys are the navigation stack's settings (StackConfig) and, with",
        "`topological_map = true`, its topological map's (TopomapConfig).",
        "",
        *key_table(agent_schema(), agent_docs),
        "",
        "## `[[scenarios]]`",
        "",
        *key_table(schema_of(ScenarioSpec), attribute_docs(ScenarioSpec)),
        "",
        "## Components",
        "",
        "The parameters of each built-in component, from its signature; what they do is in the docstring",
        "of the class named. Plugins add components of their own (`hybridnav plugins` lists what is installed,",
        "`hybridnav eval keys --plugins` their parameters).",
    ]
    out += _component_sections(components)
    return "\n".join(out) + "\n"
