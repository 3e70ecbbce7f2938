"""Training throughput per local model, in samples per second: fp32 against bf16 autocast (with and without
channels_last), same process, same batch, same model.

Sizes come from a training profile (default `cpu`, what `reproduce --plan cpu` trains; `--profile paper`
for the published sizes at 128×96). The batch has the shared-frame layout SampleIndex builds with the
profile's neighbour runs, so per-frame encoders (LBPM, ViKiNG) see as many distinct frames as in training.

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/bench_train_step.py --models gnm viking lbpm --steps 4

`--breakdown` splits an fp32 step into its parts instead: building the batch from a SampleIndex (the
frames are decoded once, when the dataset is read, so this is gathering and converting), the forward
pass with the loss, the backward pass and the optimiser step, and times fp32 with channels_last beside
it, so what is cheap to take is measured, not guessed.

On a CPU without bf16 instructions, where `--bf16` is refused (hybridnav.precision), the bf16 rows still
time the emulation, so the refusal's reason stays measured, and say "refused here".
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hybridnav.precision import native_bf16
from hybridnav.registry import create
from hybridnav.train.profiles import get_profile
from hybridnav.train.trainer import autocast_context, to_device

# bf16 without channels_last is timed to show why `--bf16` turns channels_last on: the trainer never runs it.
SETTINGS = (("fp32", False, False), ("bf16 + channels_last", True, True), ("bf16 alone (not used)", True, False))


def shared_frame_batch(
    batch_size: int, width: int, height: int, horizon: int, run: int, context: int = 5
) -> dict[str, torch.Tensor]:
    """batch_size samples in runs of `run` consecutive times (neighbours share their context frames)."""
    g = torch.Generator().manual_seed(0)
    runs = -(-batch_size // run)
    span = run + context + 20
    start = (torch.arange(batch_size) // run) * span + torch.arange(batch_size) % run
    return {
        "frames": torch.rand(runs * span, 3, height, width, generator=g),
        "context_idx": start[:, None] + torch.arange(context)[None, :],
        "current_idx": start + context,
        "goal_idx": start + context + torch.randint(0, 20, (batch_size,), generator=g),
        "distance": torch.randint(0, 21, (batch_size,), generator=g).float(),
        "waypoints": torch.randn(batch_size, horizon, 4, generator=g),
        "gnss_offset": torch.randn(batch_size, 2, generator=g),
        "action_mask": torch.ones(batch_size),
        "negative": torch.zeros(batch_size, dtype=torch.bool),
        "depth": torch.rand(runs * span, height, width, generator=g) * 10.0,
    }


def median_step_s(
    model_name: str, kwargs: dict, batch: dict[str, torch.Tensor], steps: int, bf16: bool, channels_last: bool
) -> float:
    torch.manual_seed(0)
    model = create("local_model", model_name, **kwargs)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=5e-4)
    device = torch.device("cpu")
    batch = to_device(batch, device, channels_last)
    times = []
    for _ in range(steps + 1):  # the first step warms up allocators and kernels
        t0 = time.perf_counter()
        with autocast_context(device, bf16):
            loss, _ = model.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:])


def synthetic_index(width: int, height: int, horizon: int, frames: int = 300, recordings: int = 8):
    """A SampleIndex over random-image trajectories of the profile's frame size (what training gathers from)."""
    import numpy as np

    from hybridnav.camera import FrontCameraSpec
    from hybridnav.data.samples import SampleIndex
    from hybridnav.types import Trajectory

    rng = np.random.default_rng(0)
    t = np.arange(frames) * 0.25
    trajectories = [
        Trajectory(
            f"rec{i}",
            rng.integers(0, 256, (frames, height, width, 3), dtype=np.uint8),
            np.stack([t * 0.8, np.sin(t) + i], axis=1),
            np.zeros(frames),
            np.stack([45.0 + t * 1e-6, 7.0 + np.full(frames, i * 1e-5)], axis=1),
            FrontCameraSpec(width, height).model(),
            depth=rng.uniform(0.5, 10.0, (frames, height, width)).astype(np.float32),
        )
        for i in range(recordings)
    ]
    return SampleIndex(trajectories, context_size=5, max_distance=20, horizon=horizon, seed=0)


def breakdown(name: str, kwargs: dict, profile, steps: int) -> None:
    """Median seconds of each part of an fp32 step, and the whole step with channels_last."""
    import numpy as np

    width, height = profile.image_size
    index = synthetic_index(width, height, int(kwargs.get("horizon", 5)))
    run = profile.neighbour_run
    starts = np.random.default_rng(1).permutation(len(index) // run)[: -(-profile.batch_size // run)] * run
    ids = np.concatenate([np.arange(s, s + run) for s in starts])[: profile.batch_size]
    torch.manual_seed(0)
    model = create("local_model", name, **kwargs)
    opt = torch.optim.Adam(model.parameters(), lr=5e-4)
    parts: dict[str, list[float]] = {"batch": [], "forward + loss": [], "backward": [], "optimiser step": []}
    for k in range(steps + 1):
        t0 = time.perf_counter()
        batch = index.batch(ids)
        t1 = time.perf_counter()
        loss, _ = model.loss(batch)
        t2 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        if k:  # the first step warms up allocators and kernels
            for key, value in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                parts[key].append(value)
    medians = {k: statistics.median(v) for k, v in parts.items()}
    total = sum(medians.values())
    shares = ", ".join(f"{k} {v * 1e3:.0f} ms ({100 * v / total:.0f}%)" for k, v in medians.items())
    print(f"{name:8s} fp32 step {total:5.2f} s: {shares}")
    base = median_step_s(name, kwargs, batch, steps, False, False)
    cl = median_step_s(name, kwargs, batch, steps, False, True)
    print(f"{name:8s} fp32 + channels_last: {base / cl:4.2f}x fp32 ({cl:5.2f} s vs {base:5.2f} s per step)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["gnm", "viking", "lbpm"])
    parser.add_argument("--profile", default="cpu", help="training profile whose sizes to time (cpu, paper)")
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--breakdown", action="store_true", help="time the parts of an fp32 step instead")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    profile = get_profile(args.profile)
    width, height = profile.image_size
    print(
        f"profile {profile.name}: batch {profile.batch_size}, {width}x{height}, neighbour runs of "
        f"{profile.neighbour_run}, {args.threads} threads, median of {args.steps} steps"
    )
    native = native_bf16(torch.device("cpu"))
    if not native:
        print(
            "this CPU has no bf16 instructions (AVX512-BF16 or AMX): `hybridnav train --bf16` refuses to run here; "
            "the bf16 rows time the emulation it refuses (1 step after the warm-up)"
        )
    if args.breakdown:
        for name in args.models:
            breakdown(name, profile.model_kwargs(name), profile, args.steps)
        return
    for name in args.models:
        kwargs = profile.model_kwargs(name)  # the cpu profile's include its 64×48 frame size
        horizon = int(kwargs.get("horizon", 5))
        batch = shared_frame_batch(profile.batch_size, width, height, horizon, profile.neighbour_run)
        ref = None
        for label, bf16, channels_last in SETTINGS:
            steps = args.steps if native or not bf16 else 1
            seconds = median_step_s(name, kwargs, batch, steps, bf16, channels_last)
            ref = ref or seconds
            refused = ", refused here" if bf16 and not native else ""
            print(
                f"{name:8s} {label:22s} {profile.batch_size / seconds:7.1f} samples/s  ({seconds:5.2f} s/step, "
                f"{ref / seconds:4.2f}x fp32{refused})"
            )


if __name__ == "__main__":
    main()
