"""Training one model from Python: `train_model("gnm", data, out)` is what `hybridnav train` and
`hybridnav reproduce` call.

One trainer serves every local model and GBPM. GBPM differs only in what it learns from (map training_data of the
generated worlds, or a robot's GNSS tracks over an overhead image) and what its epoch is chosen on (validation
AUROC against far/close for the local models, Table I's headline figure). Everything a bad argument can break
is refused before any data is read or any file written; rerunning with the same `out` resumes.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.lock import writer_lock
from hybridnav.outputs import check_output_dir
from hybridnav.schema import check_params
from hybridnav.seeding import seed_everything
from hybridnav.train.profiles import Profile, get_profile

GLOBAL_NETWORKS = ("gbpm",)  # trained here, served by a global model wrapper (see checkpoint.NETWORKS)


def trainable() -> list[str]:
    """Every registered local model (plugins included) plus the global networks."""
    from hybridnav.registry import names

    return [*names("local_model"), *GLOBAL_NETWORKS]


def listed_models() -> list[str]:
    """The paper's models, then every installed plugin's local model (entry points of other packages, read
    without importing them, so `hybridnav --help` stays quick)."""
    from importlib.metadata import entry_points

    from hybridnav.registry import KINDS

    plugins = sorted(
        ep.name
        for ep in entry_points(group=KINDS["local_model"])
        if (dist := getattr(ep, "dist", None)) is not None and dist.name != "hybridnav"
    )
    return ["lbpm", "gnm", "viking", "vint", "nomad", "gbpm", *plugins]


@dataclass(frozen=True)
class TrainSettings:
    """What a training run may change over its profile; None keeps the profile's value. The names are
    `hybridnav train`'s flags."""

    profile: str = "paper"
    epochs: int | None = None
    lr: float | None = None
    batch_size: int | None = None
    seed: int = 0
    device: str = "auto"
    dataset: str | None = None  # format of the data (default: detected); local models only
    bf16: bool = False
    channels_last: bool = False
    neighbour_run: int | None = None
    lr_schedule: str | None = None
    model_params: Mapping[str, Any] | None = None  # constructor arguments over the profile's
    restart: bool = False
    overhead: str | Path | None = None  # gbpm only: the overhead image a robot's GNSS tracks lie on


def model_kwargs(
    model: str, profile: Profile, factory: Any, where: str, given: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The profile's constructor arguments with `given` over them, checked before any data is read."""
    kwargs = {**profile.model_kwargs(model), **dict(given or {})}
    check_params(factory, kwargs, where=f"{where} (profile {profile.name}, --model-param)")
    return kwargs


def local_model_and_data(
    model: str,
    data: str | Path,
    profile: Profile,
    seed: int = 0,
    dataset: str | None = None,
    neighbour_run: int | None = None,
    model_params: Mapping[str, Any] | None = None,
) -> tuple[Any, Any]:
    """The local model and its TrainingData; a model that lifts images (takes `camera`) gets the data's camera."""
    from hybridnav.registry import create, get
    from hybridnav.train.local_data import (
        HORIZON,
        LocalTrainingData,
        common_camera,
        read_trajectories,
        split_trajectories,
    )

    factory = get("local_model", model)
    kwargs = model_kwargs(model, profile, factory, f"local_model '{model}'", model_params)
    given = dict(model_params or {})  # frames are read at the size the model is built for
    width, height = (
        int(given.get("image_width", profile.image_size[0])),
        int(given.get("image_height", profile.image_size[1])),
    )
    trajectories = read_trajectories(data, dataset, image_width=width, image_height=height)
    split = split_trajectories(data, trajectories, need_val=True)
    parameters = inspect.signature(factory).parameters
    if "image_width" in parameters and "image_height" in parameters:  # the frames as read, for any model
        kwargs.update(image_width=width, image_height=height)
    if "camera" in parameters:
        kwargs["camera"] = common_camera(trajectories, data).to_dict()
    network = create("local_model", model, **kwargs)
    sampling = profile.data_kwargs(model)  # action_distances, neighbour_run, mirror
    profile_run = int(sampling.pop("neighbour_run", profile.neighbour_run))
    training_data = LocalTrainingData.from_trajectories(
        split.train,
        split.val,
        seed=seed,
        model_context=int(network.context_size),
        horizon=int(getattr(network, "horizon", HORIZON)),
        max_train_samples=profile.max_train_samples,
        max_val_samples=profile.max_val_samples,
        neighbour_run=profile_run if neighbour_run is None else neighbour_run,
        **sampling,
    )
    return network, training_data


def _refuse_a_planner(name: str) -> None:
    """A local model class without weights (dwa, arc-fan) is refused before anything is read or printed."""
    from hybridnav.interfaces import LearnedLocalModel, require_learned
    from hybridnav.registry import get

    factory = get("local_model", name)
    if isinstance(factory, type) and not issubclass(factory, LearnedLocalModel):
        require_learned(factory, name, "`hybridnav train`")  # type: ignore[arg-type]  # raises: not learned


def train_model(
    model: str, data: str | Path, out: str | Path, settings: TrainSettings | None = None
) -> list[dict[str, Any]]:
    """Train `model` on `data` into `out` (resumed from its last complete epoch); returns the epoch history."""
    settings = settings or TrainSettings()
    if model not in trainable():
        raise HybridnavError(f"unknown model '{model}' for `hybridnav train`; models: {', '.join(trainable())}")
    if settings.overhead and model != "gbpm":
        raise HybridnavError(f"--overhead applies to gbpm (its map's image); {model} reads only --data")
    if model not in GLOBAL_NETWORKS:
        _refuse_a_planner(model)
    from hybridnav.device import resolve_device

    resolve_device(settings.device)  # a missing GPU is refused before split.json or a checkpoint is written
    check_output_dir(out)
    with writer_lock(out, "training folder"):  # before any data is read
        return _train(model, data, out, settings)


def _train(model_name: str, data: str | Path, out: str | Path, s: TrainSettings) -> list[dict[str, Any]]:
    data_dir = Path(data)
    from hybridnav.device import resolve_device
    from hybridnav.precision import check_bf16
    from hybridnav.train.trainer import Selection, fit

    profile = get_profile(s.profile)
    evaluate: Any
    fit_settings: dict[str, Any] = {
        "epochs": profile.epochs_for(model_name) if s.epochs is None else s.epochs,
        "lr": profile.lr if s.lr is None else s.lr,
        "batch_size": profile.batch_size if s.batch_size is None else s.batch_size,
        "seed": s.seed,
        "device": s.device,
        "resume": not s.restart,
        "bf16": s.bf16,
        "channels_last": s.channels_last or s.bf16 or profile.channels_last,
        "lr_schedule": s.lr_schedule or profile.lr_schedule,
    }
    if s.bf16:  # refused before any data is read
        check_bf16(resolve_device(s.device), "--bf16")
    if s.bf16 and not s.channels_last:
        print("--bf16: training in channels_last as well (bf16 alone was 0.83-0.90x fp32's speed here; docs/speed.md)")
    seed_everything(s.seed)
    if model_name == "gbpm":
        if s.dataset:
            raise HybridnavError("--dataset applies to local models; gbpm reads the generated worlds in --data")
        from hybridnav.data.coverage_worlds import route_settings, write_map_worlds
        from hybridnav.data.gbpm_tiles import GBPMTiles
        from hybridnav.models.gbpm import GBPM
        from hybridnav.models.gbpm import evaluate as evaluate_map

        model = GBPM(**model_kwargs(model_name, profile, GBPM, "network 'gbpm'", s.model_params))
        if s.overhead:
            from hybridnav.data.coverage_worlds import load_gnss_coverage
            from hybridnav.data.raster_io import load_overhead

            overhead = load_overhead(Path(s.overhead), None, None, None)
            training_data: Any = GBPMTiles.from_worlds(
                load_gnss_coverage(data, overhead), **profile.data_kwargs("gbpm")
            )
        else:
            training_data = GBPMTiles(data, **profile.data_kwargs("gbpm"))
        write_map_worlds(Path(out), training_data.worlds, [] if s.overhead else route_settings(data_dir))
        kind, select, evaluate = "network", Selection("val_auroc", higher_is_better=True), evaluate_map
    else:
        from hybridnav.train.local_validation import local_metrics

        model, training_data = local_model_and_data(
            model_name, data, profile, s.seed, s.dataset, s.neighbour_run, s.model_params
        )
        kind, evaluate = "local_model", local_metrics
        select = Selection("val_far_close", higher_is_better=True)  # Table I's headline figure
    print(
        f"training {model_name} ({profile.name} profile) on {data}; checkpoints in {out} "
        f"(rerun the same command to resume)"
    )
    from hybridnav.data.generate import read_manifest

    generated = read_manifest(data_dir) if data_dir.is_dir() else None
    history = fit(
        model,
        training_data,
        out,
        model_name=model_name,
        kind=kind,
        evaluate=evaluate,
        select=select,
        data_world_generator=(generated or {}).get("world_generator"),
        **fit_settings,
    )
    best = select.best(history)
    if best is not None:
        print(
            f"done: {len(history)} epochs; kept epoch {best['epoch']} ({select.metric} {best[select.metric]:.4g}, "
            f"the best on validation); checkpoint {out}"
        )
    if model_name == "gbpm":
        from hybridnav.map_checks import constant_map_problem

        problem = constant_map_problem(out)
        if problem:
            print(f"warning: {problem}")
    return history
