"""Checkpoints that load without executing code and survive a kill at any moment.

Layout of a training output directory:

    OUT/latest.json            pointer {"checkpoint": "epoch_0003", ...}, replaced atomically
    OUT/chosen.json            pointer to the epoch kept for use (the best on validation), if training chose one
    OUT/epoch_0003/model.safetensors
    OUT/epoch_0003/config.json   kind, registry name, constructor kwargs, weights sha256
    OUT/epoch_0003/optimizer.pt  optimizer state (torch.load(weights_only=True))
    OUT/epoch_0003/trainer.json  epoch, history, hyper-parameters

A checkpoint directory is written whole under a temporary name and renamed into place, then the
pointer is swapped with os.replace, and only then is the previous checkpoint removed. So at every
instant the pointer names a complete checkpoint, which is what makes resume safe. Resume continues
from latest.json; everything that uses a model (Table I, the closed loop, `eval validate`) loads the
chosen epoch when there is one. The chosen pointer is moved before the latest one, so a kill between
the two leaves an epoch that resume redoes identically and chooses again.

Models are rebuilt from config.json through the registry (`create(kind, name, **config)`), never by
unpickling, so a checkpoint from an untrusted source cannot run code.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.io import file_sha256, read_json, write_json
from hybridnav.pretrained import is_pretrained, pretrained_dir
from hybridnav.registry import KINDS, create, get
from hybridnav.source_identity import staleness

FORMAT = "hybridnav-checkpoint/1"
POINTER = "latest.json"
CHOSEN = "chosen.json"
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
OPTIMIZER = "optimizer.pt"
TRAINER = "trainer.json"
CORRUPT = "the checkpoint is corrupt, "  # what a damaged JSON file of a checkpoint means, before the fix

# Trainable networks that are not registry components themselves: the registry's global model of the same name
# wraps one for inference and names its class as `network` (hybridnav.models.gbpm.GBPMGlobalModel.network), so
# the core reaches model code only through the registry. Fixed allow-list: a checkpoint can only name code we ship.
NETWORKS = ("gbpm",)


@dataclass
class TrainingState:
    """What resume needs besides the weights."""

    checkpoint_dir: Path
    optimizer: dict[str, Any] | None
    trainer: dict[str, Any]


def write_weights(state: dict[str, torch.Tensor], path: Path) -> None:
    """A safetensors file with the mode the umask gives any new file: safetensors writes 0600 (through a private
    temporary), so a checkpoint shared by copying had weights no one else could read beside a readable config."""
    save_file(state, str(path))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _state_dict(model: nn.Module) -> dict[str, torch.Tensor]:
    # safetensors refuses shared or non-contiguous storage; clone keeps each tensor standalone.
    return {k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}


def save_checkpoint(
    out_dir: str | Path,
    model: nn.Module,
    model_name: str,
    kind: str = "local_model",
    *,
    optimizer: torch.optim.Optimizer | None = None,
    trainer: dict[str, Any] | None = None,
    tag: str = "final",
    chosen: bool = False,
    trained_with: dict[str, Any] | None = None,
) -> Path:
    """Write model (+ optimizer and trainer state) as OUT/<tag>/ and point latest.json at it.

    kind is a registry kind ("local_model", ...) or "network" for entries of NETWORKS. Returns the
    checkpoint directory. With `chosen`, chosen.json points at it too. OUT keeps the checkpoints the
    two pointers name: the others are removed once the pointers have moved. `trained_with`
    (source_identity.trained_with) lets loading tell when the code has moved on since.
    """
    if kind != "network" and kind not in KINDS:
        raise HybridnavError(f"save_checkpoint: unknown kind '{kind}'; use one of {', '.join(KINDS)} or 'network'")
    if kind == "network" and model_name not in NETWORKS:
        raise HybridnavError(f"save_checkpoint: network '{model_name}' is not in NETWORKS ({', '.join(NETWORKS)})")
    config_fn = getattr(model, "config", None)
    if not callable(config_fn):
        raise HybridnavError(
            f"save_checkpoint: {type(model).__name__} has no config() returning its constructor kwargs"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = tag
    for k in range(1, 1000):  # never overwrite a directory the pointer may still name
        if not (out / name).exists():
            break
        name = f"{tag}.{k}"
    final = out / name
    tmp = out / f".{name}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    write_weights(_state_dict(model), tmp / WEIGHTS)
    meta = {
        "format": FORMAT,
        "kind": kind,
        "name": model_name,
        "config": config_fn(),
        "weights_sha256": file_sha256(tmp / WEIGHTS),
    }
    if trained_with is not None:
        meta["trained_with"] = trained_with
    try:
        (tmp / CONFIG).write_text(json.dumps(meta, indent=2, sort_keys=True), encoding="utf-8")
    except TypeError as exc:
        raise HybridnavError(f"save_checkpoint: {model_name}.config() is not JSON-serialisable ({exc})") from exc
    if optimizer is not None:
        torch.save(optimizer.state_dict(), tmp / OPTIMIZER)
    if trainer is not None:
        (tmp / TRAINER).write_text(json.dumps(trainer, indent=2, sort_keys=True), encoding="utf-8")
    for f in tmp.iterdir():
        with f.open("rb") as fh:
            os.fsync(fh.fileno())
    os.replace(tmp, final)
    pointer = {"checkpoint": name, "kind": kind, "name": model_name, "epoch": (trainer or {}).get("epoch")}
    if chosen:
        write_json(out / CHOSEN, {**pointer, "selection": (trainer or {}).get("selection")})
    write_json(out / POINTER, pointer)
    keep = {name, _pointer_target(out, CHOSEN)}
    for child in out.iterdir():  # earlier checkpoints, and leftovers of a run killed mid-write
        if child.is_dir() and child.name not in keep and ((child / CONFIG).is_file() or child.name.endswith(".tmp")):
            shutil.rmtree(child)
    return final


def _pointer_target(out: Path, pointer_name: str = POINTER) -> str | None:
    pointer = out / pointer_name
    if not pointer.is_file():
        return None
    return read_json(pointer, f"delete {pointer} and retrain", CORRUPT).get("checkpoint")


def resolve(path: str | Path, latest: bool = False) -> Path:
    """A training output dir or a checkpoint dir itself → the checkpoint dir. A training dir gives its
    chosen epoch (chosen.json) when it has one, else, or with `latest`, the last epoch (latest.json).
    `pretrained:<name>` gives a checkpoint shipped with the package (hybridnav.pretrained)."""
    path = pretrained_dir(path) if is_pretrained(path) else Path(path)
    if (path / CONFIG).is_file():
        return path
    names = (POINTER,) if latest else (CHOSEN, POINTER)
    for pointer_name in names:
        if not (path / pointer_name).is_file():
            continue
        target = _pointer_target(path, pointer_name)
        ckpt = path / str(target)
        if not target or not (ckpt / CONFIG).is_file():
            raise HybridnavError(
                f"{path / pointer_name}: points at '{target}', which is not a complete checkpoint; "
                f"delete {path / pointer_name} and retrain with `hybridnav train MODEL --out {path}`"
            )
        return ckpt
    raise HybridnavError(
        f"{path}: no checkpoint here (neither {POINTER} nor {CONFIG}); "
        f"train one with `hybridnav train MODEL --data DIR --out {path}`"
    )


def has_checkpoint(out_dir: str | Path) -> bool:
    return (Path(out_dir) / POINTER).is_file()


def read_config(path: str | Path) -> dict[str, Any]:
    """config.json of the checkpoint at `path` (kind, name, config, weights_sha256), validated."""
    ckpt = resolve(path)
    meta = read_json(ckpt / CONFIG, "retrain into a fresh --out directory", CORRUPT)
    for key, tp in (("format", str), ("kind", str), ("name", str), ("config", dict), ("weights_sha256", str)):
        if not isinstance(meta.get(key), tp):
            raise HybridnavError(
                f"{ckpt / CONFIG}: key '{key}' missing or not a {tp.__name__}; "
                f"the checkpoint is corrupt, retrain into a fresh --out directory"
            )
    if meta["format"] != FORMAT:
        raise HybridnavError(
            f"{ckpt / CONFIG}: key 'format' is '{meta['format']}', expected '{FORMAT}'; "
            f"retrain with this version of hybridnav"
        )
    return meta


def build_model(kind: str, name: str, config: dict[str, Any]) -> nn.Module:
    """Construct a fresh model the way a checkpoint's config.json describes it."""
    if kind == "network":
        if name not in NETWORKS:
            raise HybridnavError(f"network '{name}' is not a known trainable network; known: {', '.join(NETWORKS)}")
        network = getattr(get("global_model", name), "network", None)
        if not isinstance(network, type):
            raise HybridnavError(f"global_model '{name}' names no trainable `network` class; reinstall hybridnav")
        return network(**config)
    return create(kind, name, **config)


def _verified_weights(ckpt: Path, meta: dict[str, Any]) -> Path:
    """The weights file, refused unless it exists and matches the sha256 its config.json recorded."""
    weights = ckpt / WEIGHTS
    fix = "retrain into a fresh --out directory or restore the file"
    if not weights.is_file():
        raise HybridnavError(f"{weights}: weights file missing; {fix}")
    if file_sha256(weights) != meta["weights_sha256"]:
        raise HybridnavError(
            f"{weights}: checksum does not match {ckpt / CONFIG}[weights_sha256] (truncated or corrupt); {fix}"
        )
    return weights


def _fill(model: nn.Module, weights: Path, meta: dict[str, Any]) -> None:
    """Load safetensors (never a pickle) into `model`, every tensor name and shape required to fit."""
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise HybridnavError(
            f"{weights}: not a readable safetensors file ({exc}); retrain into a fresh --out directory"
        ) from exc
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:  # a diverged run or a damaged file: it would load and then steer on NaN
        raise HybridnavError(
            f"{weights}: {len(bad)} tensor(s) hold NaN or infinite values (first: '{bad[0]}'); the run that wrote "
            "them diverged or the file was damaged; retrain into a fresh --out directory"
        )
    check_dtypes(weights, state, model, meta)
    mismatch = _mismatch(state, model.state_dict())
    if mismatch:  # named here, briefly: torch's own message lists every key and shape, a kilobyte on one line
        raise HybridnavError(
            f"{weights}: weights do not fit {type(model).__name__} as the {CONFIG} beside them describes it "
            f"({mismatch}); the checkpoint belongs to another model version or its config.json was edited, retrain it"
        )
    model.load_state_dict(state, strict=True)


def _mismatch(state: dict[str, torch.Tensor], expected: dict[str, torch.Tensor]) -> str:
    """How a file's tensors differ from the model's, in a few words ("" when they fit): counts and the first of each."""
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    shaped = sorted(k for k in set(state) & set(expected) if state[k].shape != expected[k].shape)
    parts = [f"{len(missing)} tensor(s) missing, first '{missing[0]}'"] if missing else []
    parts += [f"{len(extra)} unexpected, first '{extra[0]}'"] if extra else []
    if shaped:
        k = shaped[0]
        parts.append(
            f"{len(shaped)} of another shape, first '{k}': {list(state[k].shape)} in the file, "
            f"{list(expected[k].shape)} in the model"
        )
    return "; ".join(parts)


STORED_DTYPES = ("float32", "float16")  # what save_checkpoint and `pretrained export` (fp16) write


def check_dtypes(weights: Path, state: dict[str, torch.Tensor], model: nn.Module, meta: dict[str, Any]) -> None:
    """Refuse tensors whose dtype is neither what config.json says was stored (key 'weights_dtype', float32 when
    absent) nor what the model holds.

    load_state_dict casts whatever it is given: float tensors cast to int8 load as near-zero weights and a
    float64 file under a config that says float16 loads too, so an edited file would run and score nothing."""
    config = weights.with_name(CONFIG)
    stored = meta.get("weights_dtype", "float32")
    if stored not in STORED_DTYPES:
        raise HybridnavError(
            f"{config}: key 'weights_dtype' is {stored!r}, not one of {', '.join(STORED_DTYPES)}; "
            "restore config.json or retrain into a fresh --out directory"
        )
    expected = model.state_dict()
    for name, tensor in state.items():
        own = expected.get(name)
        if own is None:
            continue  # a name the model lacks: load_state_dict names it
        # float16 storage is the export's cast of every float tensor; otherwise a tensor is stored as the model holds it
        want = torch.float16 if stored == "float16" and own.is_floating_point() else own.dtype
        if tensor.dtype != want:
            raise HybridnavError(
                f"{weights}: tensor '{name}' is {str(tensor.dtype).removeprefix('torch.')}, but {config} "
                f"[weights_dtype] says {stored} and the model holds {str(own.dtype).removeprefix('torch.')}; "
                "the file was converted or config.json edited, restore both or retrain into a fresh --out directory"
            )


def _rebuild(ckpt: Path, meta: dict[str, Any]) -> nn.Module:
    try:
        return build_model(meta["kind"], meta["name"], meta["config"])
    except HybridnavError as exc:
        raise HybridnavError(f"{ckpt / CONFIG}: cannot rebuild the model: {exc}") from exc
    except (TypeError, ValueError) as exc:  # a constructor refusing an edited config in its own words
        raise HybridnavError(
            f"{ckpt / CONFIG}: cannot rebuild the model from key 'config' ({exc.__class__.__name__}: {exc}); "
            "retrain into a fresh --out directory"
        ) from exc


def load_weights(model: nn.Module, path: str | Path) -> Path:
    """Load the checkpoint's safetensors into an existing model, checking integrity first."""
    ckpt = resolve(path)
    meta = read_config(ckpt)
    _fill(model, _verified_weights(ckpt, meta), meta)
    return ckpt


def load_model(path: str | Path, device: str | torch.device = "cpu") -> nn.Module:
    """Rebuild a model from a checkpoint (or training output dir) in eval mode on `device`."""
    ckpt = resolve(path)
    meta = read_config(ckpt)
    model = _rebuild(ckpt, meta)
    _fill(model, _verified_weights(ckpt, meta), meta)
    _warn_if_stale(ckpt, meta, model)
    return model.to(device).eval()


_WARNED: set[Path] = set()


def _warn_if_stale(ckpt: Path, meta: dict[str, Any], model: nn.Module) -> None:
    """One line on stderr, once per checkpoint and process, when the code moved on since it was trained.

    Weights that no longer fit are an error (_fill); weights that fit but were trained on another model
    or world still run, and their recorded figures may no longer describe what runs now."""
    changes = staleness(meta.get("trained_with"), model)
    if "trained_with" not in meta and "weights_dtype" in meta:  # `pretrained export` always records both
        changes = [
            f"{CONFIG} has no key 'trained_with' (removed?), so the model code or world generator may have changed"
        ]
    if not changes or ckpt in _WARNED:
        return
    _WARNED.add(ckpt)
    retrain = meta.get("retrain") or f"hybridnav train {meta['name']} --data DIR --out {ckpt.parent}"
    print(
        f"warning: {ckpt}: {'; '.join(changes)} since it was trained, so its recorded figures may not hold; "
        f"retrain with `{retrain}`",
        file=sys.stderr,
    )


# (weights sha256, kind/name/config) of checkpoints verify_checkpoint has rebuilt in this process.
_VERIFIED: set[tuple[str, str]] = set()


def verify_checkpoint(path: str | Path) -> dict[str, Any]:
    """Check a checkpoint in full without running it; returns its config.json.

    Reading config.json and hashing the weights is not enough: an edited config (another width_mult),
    a garbage or pickled model.safetensors with a matching sha256, or a model kind that does not build
    would each pass, then fail in every episode. So the model is built on the CPU from its saved config
    and the weights are loaded into it, exactly as load_model does. That costs a model construction
    (docs/speed.md, "Costs the code is built around"), so a content already
    verified in this process (same weights hash, same kind, name and config) is not rebuilt: `eval run`
    validates, and `reproduce` validates each sweep, without paying twice.
    """
    ckpt = resolve(path)
    meta = read_config(ckpt)
    weights = _verified_weights(ckpt, meta)
    key = (meta["weights_sha256"], json.dumps([meta["kind"], meta["name"], meta["config"]], sort_keys=True))
    if key not in _VERIFIED:
        _fill(_rebuild(ckpt, meta), weights, meta)
        _VERIFIED.add(key)
    return meta


def load_training_state(out_dir: str | Path) -> TrainingState:
    """Optimizer and trainer state of the latest checkpoint, for resume."""
    ckpt = resolve(out_dir, latest=True)
    trainer = read_json(ckpt / TRAINER, f"delete {out_dir} to train from scratch", CORRUPT)
    opt_path = ckpt / OPTIMIZER
    optimizer = None
    if opt_path.is_file():
        try:
            optimizer = torch.load(opt_path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several unrelated types for truncated/corrupt pickles
            raise HybridnavError(
                f"{opt_path}: optimizer state unreadable ({exc.__class__.__name__}); "
                f"delete {out_dir} to train from scratch"
            ) from exc
    return TrainingState(ckpt, optimizer, trainer)


def trainer_info(path: str | Path) -> dict[str, Any]:
    """trainer.json of a checkpoint (epoch, history, settings); {} for one saved outside the trainer."""
    ckpt = resolve(path)
    if not (ckpt / TRAINER).is_file():
        return {}
    return read_json(ckpt / TRAINER, "retrain into a fresh --out directory", CORRUPT)


def kept_epoch_record(info: dict[str, Any]) -> dict[str, Any]:
    """The kept epoch's own history record from a trainer_info() dict ({} when it has none)."""
    return next((h for h in info.get("history", []) if h.get("epoch") == info.get("epoch")), {})
