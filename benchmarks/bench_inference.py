"""LBPM deployment step (context 5 + current + goal, K = 8) against GNM's, ViNT's and NoMaD's, same process.

LBPM figures, each in the runtime the navigation stack picks by default (`local_runtime = "auto"`, which is
onnxruntime for LBPM on a CPU) and in eager torch:
- cold: the feature cache is cleared before each step, so all 6 observation frames go through the trunk
  (the first step of an episode; the stacked goal encoder reads the goal's pixels, nothing to encode);
- cached: a sliding window as on the robot (each step brings one new current frame, the oldest
  context frame leaves, the goal stays), frames keyed by their timestamp ids;
- cached, pixel digest: the same, but without ids, so frames are keyed by hashing their pixels.
GNM (hybridnav.baselines.gnm:GNM) is timed on the same frames in eager torch (`GNM step`, the yardstick the
ratios use) and in the runtime the stack picks for it. ViNT and NoMaD are timed cold (their token cache
emptied) and cached, in the runtime the stack picks, on frames of their own sizes; NoMaD's K diffusion
samples go through each of its 10 denoising iterations as one batch. The yardstick and the cached LBPM step are timed
step by step in turn, so a busy spell on a shared CPU lands on both; the median of the per-step ratios is
printed too.

    .venv/bin/python benchmarks/bench_inference.py [--steps 30] [--threads 1] [--checkpoint runs/cpu/lbpm
    --gnm-checkpoint runs/cpu/gnm]

The default is one thread, what each closed-loop worker runs (workers are the parallelism). bf16 rows run as
the stack's `local_precision = "bf16"` does (torch autocast, channels_last weights). The script prints how
far the onnxruntime and bf16 candidates are from eager fp32's on the same steps.

On a CPU shared with other jobs, set OMP_WAIT_POLICY=PASSIVE: spinning OpenMP workers that lose
their core stall every parallel region. With PASSIVE, though, every parallel region of a batch-1 step
wakes a sleeping thread, so at --threads 2 each step is slower than at 1 (docs/speed.md, "The LBPM decision step").
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from hybridnav.baselines.gnm import GNM
from hybridnav.baselines.nomad import NoMaD
from hybridnav.baselines.vint import ViNT
from hybridnav.checkpoint import load_model
from hybridnav.models.lbpm import LBPM
from hybridnav.models.tokens import clear_tokens
from hybridnav.nav.config import StackConfig
from hybridnav.nav.runtime import decision_runtime
from hybridnav.precision import native_bf16
from hybridnav.types import DecisionInput


def median_ms(step: Callable[[int], object], steps: int, warmup: int = 3) -> float:
    for i in range(warmup):
        step(i)
    times = []
    for i in range(warmup, warmup + steps):
        start = time.perf_counter()
        step(i)
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def interleaved_ms(
    first: Callable[[int], object], second: Callable[[int], object], steps: int, warmup: int = 3
) -> tuple[float, float, float]:
    """Medians of two steps timed alternately, and the median of their per-step ratio: on a shared CPU both
    then see the same load, where timing one after the other lets a busy spell land on either alone."""
    for i in range(warmup):
        first(i), second(i)
    a, b = [], []
    for i in range(warmup, warmup + steps):
        for step, times in ((first, a), (second, b)):
            start = time.perf_counter()
            step(i)
            times.append(time.perf_counter() - start)
    return (statistics.median(a) * 1e3, statistics.median(b) * 1e3, statistics.median(x / y for x, y in zip(a, b)))


def largest_gaps(reference: list, other: list) -> tuple[float, float]:
    """(end-point gap in metres, temporal-distance gap in steps) between two runs of the same steps."""
    end = max(float(np.abs(a.waypoints[:, -1, :2] - b.waypoints[:, -1, :2]).max()) for a, b in zip(reference, other))
    return end, max(float(np.abs(a.distance - b.distance).max()) for a, b in zip(reference, other))


def token_model_rows(name: str, model: torch.nn.Module, steps: int, k: int) -> list[tuple[str, float]]:
    """ViNT's or NoMaD's decision step, cold (token cache emptied) and cached (one new frame per step, ids), in
    the runtime the stack picks for it, on frames of its own size. NoMaD's K samples are denoised in one batch
    per iteration, with a goal image and goal-masked (exploring)."""
    model.set_runtime(decision_runtime(StackConfig(), model))
    p = model.context_size
    stream = torch.rand(p + 1 + steps + 8, 3, model.image_height, model.image_width)
    goal = torch.rand(3, model.image_height, model.image_width)
    candidates = k if isinstance(model, NoMaD) else 1

    def step(i: int, with_goal: bool = True) -> object:
        ids = list(range(i, i + p + 1))
        decision = DecisionInput(
            current=stream[i + p], context=stream[i : i + p], goal=goal if with_goal else None, frame_ids=ids
        )
        return model.propose(decision, candidates)

    def cold(i: int) -> object:
        clear_tokens(model)
        return step(i)

    what = f"{candidates} candidate{'s' * (candidates > 1)}, {model.runtime}"
    rows = [(f"{name} cold ({p + 1} frames, {what})", median_ms(cold, steps))]
    clear_tokens(model)
    rows.append((f"{name} cached (1 new frame, ids, {what})", median_ms(step, steps)))
    if isinstance(model, NoMaD):
        clear_tokens(model)
        rows.append((f"{name} cached, goal masked (exploring, {what})", median_ms(lambda i: step(i, False), steps)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--candidates", type=int, default=8)
    parser.add_argument(
        "--checkpoint",
        help="an LBPM checkpoint directory to time instead of the default-size "
        "model at random init (whose features are too small for the runtimes' gaps to show)",
    )
    parser.add_argument("--gnm-checkpoint", help="a GNM checkpoint directory to time instead of the default size")
    parser.add_argument("--vint-checkpoint", help="a ViNT checkpoint directory to time instead of the default size")
    parser.add_argument("--nomad-checkpoint", help="a NoMaD checkpoint directory to time instead of the default size")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {args.threads} threads, load average {os.getloadavg()[0]:.1f} "
        "(other jobs on the CPU inflate absolute times)"
    )
    torch.manual_seed(0)
    model = load_model(args.checkpoint).eval() if args.checkpoint else LBPM().eval()
    if not isinstance(model, LBPM):
        raise SystemExit(f"{args.checkpoint}: holds {type(model).__name__}, not an LBPM checkpoint")
    p, k = model.context_size, args.candidates
    stream = torch.rand(p + 1 + args.steps + 8, 3, model.image_height, model.image_width)
    goal = torch.rand(3, model.image_height, model.image_width)

    def window(i: int) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        return stream[i : i + p], stream[i + p], list(range(i, i + p + 1))

    def cold(i: int) -> object:
        model.clear_cache()
        context, current, ids = window(i)
        return model.propose(
            DecisionInput(current=current, context=context, goal=goal, frame_ids=ids, goal_id="goal"), k, seed=i
        )

    def cached(i: int) -> object:
        context, current, ids = window(i)
        return model.propose(
            DecisionInput(current=current, context=context, goal=goal, frame_ids=ids, goal_id="goal"), k, seed=i
        )

    def digest(i: int) -> object:
        context, current, _ = window(i)
        return model.propose(DecisionInput(current=current, context=context, goal=goal), k, seed=i)

    def fresh_cached(i: int) -> object:
        if i == 0:
            model.clear_cache()
        return cached(i)

    gnm = (
        load_model(args.gnm_checkpoint)
        if args.gnm_checkpoint
        else GNM(context_size=p, image_width=model.image_width, image_height=model.image_height)
    ).eval()

    def gnm_step(i: int) -> object:
        context, current, _ = window(i)
        return gnm.propose(DecisionInput(current=current, context=context, goal=goal), k)

    rows = []
    start = time.perf_counter()
    model.set_runtime(decision_runtime(StackConfig(), model))
    export_s = time.perf_counter() - start
    runtime = model.runtime
    rows.append((f"LBPM cold ({p + 1} frames encoded)", median_ms(cold, args.steps)))
    model.clear_cache()
    cached_ms, gnm_ms, paired = interleaved_ms(cached, gnm_step, args.steps)  # the ratio the target is on
    rows.append(("LBPM cached (1 new frame, ids)", cached_ms))
    model.clear_cache()
    rows.append(("LBPM cached (1 new frame, pixel digest)", median_ms(digest, args.steps)))
    deployed = [fresh_cached(i) for i in range(4)]
    model.set_runtime("torch")
    rows.append(("LBPM cold, torch eager", median_ms(cold, args.steps)))
    model.clear_cache()
    rows.append(("LBPM cached, torch eager (ids)", median_ms(cached, args.steps)))
    reference = [fresh_cached(i) for i in range(4)]  # eager fp32: what the other settings are compared with
    # bf16 as the stack runs it (local_precision = "bf16"): autocast, weights in channels_last, torch runtime.
    # Without bf16 instructions the stack refuses it; the rows then time the emulation, over fewer steps.
    native = native_bf16(torch.device("cpu"))
    refused, bf16_steps = ("", args.steps) if native else (", refused here", min(args.steps, 5))
    model.to(memory_format=torch.channels_last)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        model.clear_cache()
        rows.append((f"LBPM cached, bf16 torch (ids){refused}", median_ms(cached, bf16_steps)))
        rows.append((f"LBPM cold, bf16 torch{refused}", median_ms(cold, bf16_steps)))
        low = [fresh_cached(i) for i in range(4)]
    rows.append(("GNM step (stacked frames, 1 candidate)", gnm_ms))
    gnm.set_runtime(decision_runtime(StackConfig(), gnm))
    if gnm.runtime != "torch":
        rows.append((f"GNM step, {gnm.runtime} (as the stack runs it)", median_ms(gnm_step, args.steps)))
    for name, path, factory in (("ViNT", args.vint_checkpoint, ViNT), ("NoMaD", args.nomad_checkpoint, NoMaD)):
        rows += token_model_rows(name, (load_model(path) if path else factory()).eval(), args.steps, k)
    ref = rows[0][1]
    size = f"{args.checkpoint}, trained" if args.checkpoint else "default size, random init"
    print(
        f"LBPM {size} ({sum(q.numel() for q in model.parameters()) / 1e6:.2f} M params, "
        f"{model.image_width}x{model.image_height}), context {p}, "
        f"K={k}, {args.threads} threads, median of {args.steps} steps; the stack's default runtime for it is "
        f"{runtime} (export took {export_s:.1f} s)"
    )
    for name, ms in rows:
        print(f"  {name:66s} {ms:8.2f} ms   {ref / ms:5.2f}x faster than LBPM cold")
    for name, other in ((runtime, deployed), ("bf16", low)):
        end, distance = largest_gaps(reference, other)
        print(
            f"{name} against eager fp32 on the same steps: end points within {end:.1e} m, temporal distance "
            f"within {distance:.1e} steps"
        )
    for name, ms in rows:
        if name.startswith("LBPM cached") and "digest" not in name:
            print(f"{name} / GNM step: {ms / gnm_ms:.2f} (target <= 0.35)")
    print(
        f"LBPM cached (1 new frame, ids) / GNM step, median of the {args.steps} interleaved steps' ratios: {paired:.2f}"
    )
    same = dict(rows).get(f"GNM step, {runtime} (as the stack runs it)")
    if same:
        print(f"LBPM cached / GNM step, both in {runtime}: {cached_ms / same:.2f}")


if __name__ == "__main__":
    main()
