"""`hybridnav train MODEL --data DIR --out DIR`: the same trainer for lbpm, gnm, viking and gbpm.

Rerunning the same command resumes from the last complete epoch in --out. The work is
hybridnav.train.run.train_model; this module only turns the flags into its settings.
"""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count, key_value, positive
from hybridnav.errors import HybridnavError
from hybridnav.train.profiles import PROFILES
from hybridnav.train.run import TrainSettings, listed_models, train_model
from hybridnav.train.schedule import LR_SCHEDULES


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("train", help=f"train a model ({', '.join(listed_models())}); rerun to resume")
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


def _main(args: argparse.Namespace) -> int:
    if args.quick and args.profile not in (None, "quick"):
        raise HybridnavError(f"--quick and --profile {args.profile} disagree; give one of them")
    settings = TrainSettings(
        profile="quick" if args.quick else args.profile or "paper",
        epochs=args.epochs,
        lr=args.lr,
        batch_size=args.batch_size,
        seed=args.seed,
        device=args.device,
        dataset=args.dataset,
        bf16=args.bf16,
        channels_last=args.channels_last,
        neighbour_run=args.neighbour_run,
        lr_schedule=args.lr_schedule,
        model_params=dict(args.model_param or []),
        restart=args.restart,
        overhead=args.overhead,
    )
    train_model(args.model, args.data, args.out, settings)
    return 0
