"""`hybridnav train MODEL --data DIR --out DIR`: the same trainer for lbpm, gnm, viking and gbpm.

Rerunning the same command resumes from the last complete epoch in --out.
"""

from __future__ import annotations

import argparse
import inspect
from pathlib import Path
from typing import Any

from hybridnav.cli.params import count, key_value, positive
from hybridnav.errors import HybridnavError
from hybridnav.lock import writer_lock
from hybridnav.outputs import check_output_dir
from hybridnav.schema import check_params
from hybridnav.seeding import seed_everything
from hybridnav.train.profiles import PROFILES, Profile, get_profile
from hybridnav.train.schedule import LR_SCHEDULES

GLOBAL_NETWORKS = ("gbpm",)  # trained here, served by a global model wrapper (see checkpoint.NETWORKS)


def trainable() -> list[str]:
    """Every registered local model (plugins included) plus the global networks."""
    from hybridnav.registry import names

    return [*names("local_model"), *GLOBAL_NETWORKS]


def _listed() -> list[str]:
    """The paper's models, then every installed plugin's local model (entry points of other packages, read
    without importing them, so `hybridnav --help` stays quick)."""
    from importlib.metadata import entry_points

    from hybridnav.registry import KINDS

    plugins = sorted(
        ep.name
        for ep in entry_points(group=KINDS["local_model"])
        if getattr(ep, "dist", None) is not None and ep.dist.name != "hybridnav"
    )
    return ["lbpm", "gnm", "viking", "vint", "nomad", "gbpm", *plugins]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help=f"train a model ({', '.join(_listed())}); rerun to resume")
    p.add_argument("model", help="lbpm, gnm, viking (or any registered local model), gbpm")
    p.add_argument("--data", required=True, help="dataset directory (generated, RECON .hdf5 or visualnav)")
    p.add_argument("--out", required=True, help="checkpoint directory (resumed if it holds a checkpoint)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="the profile `reproduce --quick` trains with: narrow widths, 512 samples, 4 epochs (= --profile quick)",
    )
    p.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default=None,
        help="training profile (default paper); see hybridnav/train/profiles.py",
    )
    p.add_argument("--epochs", type=count, help="default: the profile's (paper: 30)")
    p.add_argument("--lr", type=positive, help="Adam learning rate (paper: 5e-4)")
    p.add_argument("--batch-size", type=count, help="default: the profile's (paper: 32)")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="training seed: init, training samples and batch order (default 0); the split is the data's split.json",
    )
    p.add_argument("--device", default="auto", help="auto (CUDA when available), cpu or cuda")
    p.add_argument(
        "--dataset",
        choices=["recon-hdf5", "generated", "visualnav"],
        default=None,
        help="dataset format of --data (default: detected); local models only",
    )
    p.add_argument(
        "--bf16",
        action="store_true",
        help="bf16 autocast, with channels_last (faster at the paper's sizes on a CPU with AMX, no gain at "
        "the cpu profile's; refused on a CPU without bf16 instructions; lower precision; docs/speed.md)",
    )
    p.add_argument(
        "--channels-last",
        action="store_true",
        help="channels_last memory format (implied by --bf16, and the cpu profile's default)",
    )
    p.add_argument(
        "--neighbour-run",
        type=count,
        default=None,
        metavar="N",
        help="local models: shuffle runs of N consecutive samples so batches share context frames "
        "(fewer frames to encode per batch; default: the profile's, 1 = i.i.d. samples)",
    )
    p.add_argument(
        "--lr-schedule",
        choices=LR_SCHEDULES,
        default=None,
        help="constant, or cosine with a 5%% warm-up (default: the profile's)",
    )
    p.add_argument(
        "--model-param",
        type=key_value,
        action="append",
        metavar="KEY=VALUE",
        help="a model constructor argument over the profile's (repeatable; TOML values, e.g. "
        "horizon=10); saved in the checkpoint's config. image_width / image_height also set the "
        "size the frames are read at",
    )
    p.add_argument("--restart", action="store_true", help="ignore a checkpoint in --out and train from scratch")
    p.add_argument(
        "--overhead",
        metavar="MAP.png",
        help="gbpm on a robot's own recordings: their GNSS tracks over this overhead image, georeferenced by "
        "MAP.json beside it (resolution, x_min, y_max, lat0, lon0; docs/data.md)",
    )
    p.set_defaults(func=_main)


def _settings(args: argparse.Namespace, profile: Profile) -> dict[str, Any]:
    return {
        "epochs": profile.epochs_for(args.model) if args.epochs is None else args.epochs,
        "lr": profile.lr if args.lr is None else args.lr,
        "batch_size": profile.batch_size if args.batch_size is None else args.batch_size,
        "seed": args.seed,
        "device": args.device,
        "resume": not args.restart,
        "bf16": args.bf16,
        "channels_last": args.channels_last or args.bf16 or profile.channels_last,
        "lr_schedule": args.lr_schedule or profile.lr_schedule,
    }


def _model_kwargs(args: argparse.Namespace, profile: Profile, factory: Any, where: str) -> dict[str, Any]:
    """The profile's constructor arguments with --model-param over them, checked before any data is read."""
    kwargs = {**profile.model_kwargs(args.model), **dict(args.model_param or [])}
    check_params(factory, kwargs, where=f"{where} (profile {profile.name}, --model-param)")
    return kwargs


def _local(args: argparse.Namespace, profile: Profile) -> tuple[Any, Any]:
    """The local model and its TrainingData; a model that lifts images (takes `camera`) gets the data's camera."""
    from hybridnav.registry import create, get
    from hybridnav.train.local_data import (
        HORIZON,
        LocalTrainingData,
        common_camera,
        read_trajectories,
        split_trajectories,
    )

    factory = get("local_model", args.model)
    kwargs = _model_kwargs(args, profile, factory, f"local_model '{args.model}'")
    given = dict(args.model_param or [])  # frames are read at the size the model is built for
    width, height = (
        int(given.get("image_width", profile.image_size[0])),
        int(given.get("image_height", profile.image_size[1])),
    )
    trajectories = read_trajectories(args.data, args.dataset, image_width=width, image_height=height)
    split = split_trajectories(args.data, trajectories, need_val=True)
    parameters = inspect.signature(factory).parameters
    if "image_width" in parameters and "image_height" in parameters:  # the frames as read, for any model
        kwargs.update(image_width=width, image_height=height)
    if "camera" in parameters:
        kwargs["camera"] = common_camera(trajectories, args.data).to_dict()
    model = create("local_model", args.model, **kwargs)
    data = LocalTrainingData.from_trajectories(
        split.train,
        split.val,
        seed=args.seed,
        model_context=int(model.context_size),
        horizon=int(getattr(model, "horizon", HORIZON)),
        max_train_samples=profile.max_train_samples,
        max_val_samples=profile.max_val_samples,
        neighbour_run=profile.neighbour_run if args.neighbour_run is None else args.neighbour_run,
    )
    return model, data


def _refuse_a_planner(name: str) -> None:
    """A local model class without weights (dwa, arc-fan) is refused before anything is read or printed."""
    from hybridnav.interfaces import LearnedLocalModel, require_learned
    from hybridnav.registry import get

    factory = get("local_model", name)
    if isinstance(factory, type) and not issubclass(factory, LearnedLocalModel):
        require_learned(factory, name, "`hybridnav train`")  # type: ignore[arg-type]  # raises: not learned


def _main(args: argparse.Namespace) -> int:
    if args.model not in trainable():
        raise HybridnavError(f"unknown model '{args.model}' for `hybridnav train`; models: {', '.join(trainable())}")
    if args.quick and args.profile not in (None, "quick"):
        raise HybridnavError(f"--quick and --profile {args.profile} disagree; give one of them")
    if args.overhead and args.model != "gbpm":
        raise HybridnavError(f"--overhead applies to gbpm (its map's image); {args.model} reads only --data")
    if args.model not in GLOBAL_NETWORKS:
        _refuse_a_planner(args.model)
    from hybridnav.device import resolve_device

    resolve_device(args.device)  # a missing GPU is refused before split.json or a checkpoint is written
    check_output_dir(args.out)
    with writer_lock(args.out, "training folder"):  # before any data is read
        return _train(args)


def _train(args: argparse.Namespace) -> int:
    from hybridnav.device import resolve_device
    from hybridnav.precision import check_bf16
    from hybridnav.train.trainer import Selection, fit

    profile = get_profile("quick" if args.quick else args.profile or "paper")
    settings = _settings(args, profile)
    if args.bf16:  # refused before any data is read
        check_bf16(resolve_device(args.device), "--bf16")
    if args.bf16 and not args.channels_last:
        print("--bf16: training in channels_last as well (bf16 alone was 0.83-0.90x fp32's speed here; docs/speed.md)")
    seed_everything(args.seed)
    if args.model == "gbpm":
        if args.dataset:
            raise HybridnavError("--dataset applies to local models; gbpm reads the generated worlds in --data")
        from hybridnav.data.coverage_worlds import route_settings, write_map_worlds
        from hybridnav.data.gbpm_tiles import GBPMTiles
        from hybridnav.models.gbpm import GBPM, evaluate

        model = GBPM(**_model_kwargs(args, profile, GBPM, "network 'gbpm'"))
        if args.overhead:
            from hybridnav.cli.gbpm import load_overhead
            from hybridnav.data.coverage_worlds import load_gnss_coverage

            overhead = load_overhead(Path(args.overhead), None, None, None)
            data: Any = GBPMTiles.from_worlds(load_gnss_coverage(args.data, overhead), **profile.data_kwargs("gbpm"))
        else:
            data = GBPMTiles(args.data, **profile.data_kwargs("gbpm"))
        write_map_worlds(Path(args.out), data.worlds, [] if args.overhead else route_settings(args.data))
        kind, select = "network", Selection("val_auroc", higher_is_better=True)
    else:
        model, data = _local(args, profile)
        from hybridnav.eval.offline.temporal_distance import distance_metrics

        kind, evaluate = "local_model", distance_metrics
        select = Selection("val_far_close", higher_is_better=True)  # Table I's headline figure
    print(
        f"training {args.model} ({profile.name} profile) on {args.data}; checkpoints in {args.out} "
        f"(rerun the same command to resume)"
    )
    from hybridnav.data.generate import read_manifest

    generated = read_manifest(Path(args.data)) if Path(args.data).is_dir() else None
    history = fit(
        model,
        data,
        args.out,
        model_name=args.model,
        kind=kind,
        evaluate=evaluate,
        select=select,
        data_world_generator=(generated or {}).get("world_generator"),
        **settings,
    )
    best = select.best(history)
    if best is not None:
        print(
            f"done: {len(history)} epochs; kept epoch {best['epoch']} ({select.metric} {best[select.metric]:.4g}, "
            f"the best on validation); checkpoint {args.out}"
        )
    if args.model == "gbpm":
        from hybridnav.map_checks import constant_map_problem

        problem = constant_map_problem(args.out)
        if problem:
            print(f"warning: {problem}")
    return 0
