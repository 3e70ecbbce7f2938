"""`hybridnav replay RECORDING... --models NAME=CKPT... --out DIR`: each local model, open loop, over recordings.

The verb only parses; the pipeline is hybridnav.eval.offline.replay (docs/data.md shows what it writes).
"""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count, count_or_zero


def run_replay(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.replay import ReplaySettings, replay_command

    settings = ReplaySettings(
        selector=args.selector,
        goal_steps=args.goal_steps,
        goal_image=not args.no_goal_image,
        num_candidates=args.candidates,
        every=args.every,
        max_frames=args.max_frames,
        device=args.device,
        seed=args.seed,
    )
    replay_command(args.recordings, args.models, args.out, settings, args.overhead, args.gbpm)
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("replay", help="each local model's candidates on recorded frames, open loop, as a rerun .rrd")
    p.add_argument("recordings", nargs="+", metavar="RECORDING", help="dataset folders or RECON .hdf5 files")
    p.add_argument(
        "--models",
        required=True,
        nargs="+",
        metavar="NAME=CKPT",
        help="checkpoints as in `eval offline`, e.g. lbpm=pretrained:lbpm gnm=runs/gnm",
    )
    p.add_argument("--out", required=True, help="directory for replay.rrd, contact_sheet.png and replay.json")
    p.add_argument(
        "--selector", default="heuristic", help="registered selector choosing a candidate (default heuristic)"
    )
    p.add_argument("--goal-steps", type=count, default=8, help="the goal: the recording this many frames ahead (8)")
    p.add_argument("--no-goal-image", action="store_true", help="give no goal image (exploration: the GNSS goal only)")
    p.add_argument("--candidates", type=count, default=8, help="candidates per model and frame (default 8)")
    p.add_argument("--every", type=count, default=1, help="replay every N-th frame (default 1)")
    p.add_argument("--max-frames", type=count_or_zero, default=0, help="stop after this many frames (0: all)")
    p.add_argument("--overhead", help="overhead image with its georeferenced MAP.json, for the GBPM view")
    p.add_argument("--gbpm", help="GBPM checkpoint for the GBPM view: pretrained:gbpm or a `train gbpm` folder")
    p.add_argument("--device", default="cpu", help="cpu (default), auto or cuda")
    p.add_argument("--seed", type=int, default=0, help="seed of the models' sampled candidates (default 0)")
    p.set_defaults(func=run_replay)
