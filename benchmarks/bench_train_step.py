"""Training step of the baselines at the paper's size: fp32 against bf16 autocast + channels_last.

One process, same batch, same model; prints the median step time of each setting and the ratio
against the fp32 reference (9.3 s → 4.6 s for an EfficientNet batch here; docs/facts.md).

    .venv/bin/python benchmarks/bench_train_step.py --models gnm viking --steps 3 --batch-size 32
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hybridnav.registry import create
from hybridnav.train.trainer import autocast_context, to_device


def shared_frame_batch(batch_size: int, context: int = 5, width: int = 128, height: int = 96) -> dict[str, torch.Tensor]:
    """Consecutive samples of one trajectory, as SampleIndex lays them out (neighbours share context)."""
    g = torch.Generator().manual_seed(0)
    n_frames = batch_size + context + 12
    start = torch.arange(batch_size)
    return {
        "frames": torch.rand(n_frames, 3, height, width, generator=g),
        "context_idx": start[:, None] + torch.arange(context)[None, :],
        "current_idx": start + context,
        "goal_idx": start + context + torch.randint(0, 12, (batch_size,), generator=g),
        "distance": torch.randint(0, 21, (batch_size,), generator=g).float(),
        "waypoints": torch.randn(batch_size, 5, 4, generator=g),
        "gnss_offset": torch.randn(batch_size, 2, generator=g),
        "action_mask": torch.ones(batch_size),
        "negative": torch.zeros(batch_size, dtype=torch.bool),
    }


def median_step_s(name: str, batch: dict[str, torch.Tensor], steps: int, bf16: bool, channels_last: bool) -> float:
    torch.manual_seed(0)
    model = create("local_model", name)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["gnm", "viking"])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    batch = shared_frame_batch(args.batch_size)
    print(f"batch {args.batch_size}, 128x96, {args.threads} threads, median of {args.steps} steps")
    for name in args.models:
        ref = median_step_s(name, batch, args.steps, bf16=False, channels_last=False)
        fast = median_step_s(name, batch, args.steps, bf16=True, channels_last=True)
        print(f"{name:8s} fp32 {ref:6.2f} s/step   bf16+channels_last {fast:6.2f} s/step   ratio {ref / fast:4.2f}x")


if __name__ == "__main__":
    main()
