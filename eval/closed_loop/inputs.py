"""The files an experiment names: checked before any episode runs, and identified by their content.

A missing or mislabelled checkpoint would otherwise surface as one failed episode per task, or as a
GNM sitting in the ViKiNG row, an hour into a sweep. Here it is one line naming the experiment
file, the key and the fix. What identifies an input in the resume guard is its content (a
checkpoint's model, config and weights hash; a file's sha256), not its path, so moving a checkpoint
and fixing its path resumes the same store, while retraining it is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hybridnav.checkpoint import CONFIG, POINTER
from hybridnav.config import ComponentSpec
from hybridnav.errors import HybridnavError
from hybridnav.eval.provenance import checkpoint_provenance, require_model
from hybridnav.io import file_sha256
from hybridnav.pretrained import is_pretrained
from hybridnav.registry import get
from hybridnav.schema import is_path, schema_of

# Components whose `checkpoint` must hold the model they are declared as, and the kinds it may be saved as.
DECLARED_KINDS = {"local_model": ("local_model",), "global_model": ("global_model", "network")}
LOCATION_ONLY = (
    "path",
    "checkpoint_dir",
    "epoch",
    "epochs",
    "selection",
    "seed",
)  # provenance that does not change results


def _missing(path: str, where: str, fix: str) -> HybridnavError:
    return HybridnavError(
        f"{where}: {path} does not exist; {fix} (a relative path resolves against the experiment file's folder)"
    )


def checkpoint_input(path: str, where: str, kind: str, name: str) -> dict[str, Any]:
    """Provenance of a checkpoint declared as the `kind` component `name`; refuses one holding another model."""
    train = f"train it with `hybridnav train {name} --data DIR --out {path}` or fix the path"
    if not is_pretrained(path) and not Path(path).exists():
        raise _missing(path, where, train)
    try:
        prov = checkpoint_provenance(path)
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc
    kinds = DECLARED_KINDS.get(kind)
    if kinds is not None:
        point = f"point it at a `hybridnav train {name}` output"
        fix = f'declare name = "{prov.name}" or {point}' if prov.kind in kinds else point
        require_model(prov, kinds, name, where, fix)
    return prov.to_dict()


def component_inputs(spec: ComponentSpec, where: str) -> dict[str, dict[str, Any]]:
    """{"<param>": provenance} for every path parameter of a component, each checked to exist.

    A checkpoint directory gives its checkpoint provenance, a file its sha256; another directory is
    identified by its path alone (hashing a whole tree is not worth its time)."""
    schema = schema_of(get(spec.kind, spec.name))
    out: dict[str, dict[str, Any]] = {}
    if "checkpoint" in schema.keys and not spec.params.get("checkpoint", schema.keys["checkpoint"].default):
        raise HybridnavError(
            f"{where}: key 'checkpoint' is empty; set it to the directory written by "
            f"`hybridnav train {spec.name} --data DIR --out DIR`"
        )
    for key, value in spec.params.items():
        if key not in schema.keys or not is_path(schema.keys[key].type) or not isinstance(value, str) or not value:
            continue
        path, at = Path(value), f"{where}.{key}"
        if key == "checkpoint" or (path / POINTER).is_file() or (path / CONFIG).is_file():
            out[key] = checkpoint_input(value, at, spec.kind, spec.name)
        elif path.is_file():
            out[key] = {"path": value, "sha256": file_sha256(path)}
        elif path.is_dir():
            out[key] = {"path": value}
        else:
            raise _missing(value, at, "fix the path")
    return out


def identity(inputs: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The part of each input's provenance that can change results (its content, not its location)."""
    return {
        key: {k: v for k, v in prov.items() if k not in LOCATION_ONLY} or {"path": prov["path"]}
        for key, prov in inputs.items()
    }
