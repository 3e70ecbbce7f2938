"""GBPM tiled inference against one whole-map forward pass, same process, same model.

A 200 m world at 0.25 m/px is an 800×800 overhead map. The reference runs the U-Net over the
whole (mirror-padded) map at once; the tiled path is what `gbpm predict` and the `gbpm` global
model run (bounded memory, any map size). The ratio is the price of the overlaps and blending.
Also times the coverage-mask rasterisation of a long drive against a per-segment Python loop.

    .venv/bin/python benchmarks/bench_gbpm.py [--size 800] [--base-width 32] [--depth 4] [--threads 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from hybridnav.data.coverage_worlds import coverage_mask
from hybridnav.models.gbpm import GBPM, GBPMGlobalModel, tiled_predict
from hybridnav.types import RasterMap


def seconds(fn, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def loop_mask(grid: RasterMap, path: np.ndarray, half_width: float) -> np.ndarray:
    """Reference rasteriser: one segment at a time over its bounding box."""
    h, w = grid.shape
    mask = np.zeros((h, w), dtype=bool)
    rad = max(half_width / grid.resolution, np.sqrt(0.5)) + 1e-6
    px = grid.world_to_pixel(path)[:, ::-1] - 0.5
    for a, b in zip(px[:-1], px[1:]):
        c0, r0 = np.maximum(np.ceil(np.minimum(a, b) - rad).astype(int), 0)
        c1, r1 = np.minimum(np.floor(np.maximum(a, b) + rad).astype(int), [w - 1, h - 1])
        if c0 > c1 or r0 > r1:
            continue  # off the map
        rr, cc = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
        q = np.stack([cc, rr], axis=-1) - a
        d = b - a
        t = np.clip((q @ d) / max(d @ d, 1e-12), 0, 1)
        off = q - t[..., None] * d
        mask[rr, cc] |= (off**2).sum(-1) <= rad * rad
    return mask


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=800)
    ap.add_argument("--base-width", type=int, default=32)
    ap.add_argument("--depth", type=int, default=4)
    ap.add_argument("--tile", type=int, default=256)
    ap.add_argument("--overlap", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = GBPM(base_width=args.base_width, depth=args.depth).eval()
    img = np.random.default_rng(0).random((args.size, args.size, 3)).astype(np.float32)
    fn = lambda x: torch.sigmoid(model(x))  # noqa: E731
    m = model.multiple
    pad = (-args.size) % m

    def whole() -> np.ndarray:
        x = torch.from_numpy(np.pad(img, ((0, pad), (0, pad), (0, 0)), mode="symmetric")).permute(2, 0, 1)[None]
        return fn(x)[0, 0, : args.size, : args.size].numpy()

    with torch.inference_mode():
        t_whole = seconds(whole, args.repeats)
        t_tiled = seconds(lambda: tiled_predict(fn, img, args.tile, args.overlap), args.repeats)
        ref = tiled_predict(fn, img, args.tile, args.overlap)
        diff = float(np.abs(whole() - ref).mean())
    fast = GBPMGlobalModel.from_module(model, args.tile, args.overlap, device="cpu", bf16=True)
    overhead = RasterMap((img * 255).astype(np.uint8), 0.25, 0.0, args.size * 0.25)

    def bf16() -> np.ndarray:
        fast._cache = None  # time the inference, not the per-world cache
        return fast.predict(overhead).data

    t_bf16 = seconds(bf16, args.repeats)
    diff16 = float(np.abs(bf16() - ref).max())
    print(f"GBPM base_width={args.base_width} depth={args.depth}, {args.size}x{args.size} map, {args.threads} threads")
    print(f"  whole-map forward   {t_whole:7.2f} s  (reference)")
    print(
        f"  tiled {args.tile}/{args.overlap}       {t_tiled:7.2f} s  ratio {t_tiled / t_whole:.2f}x, "
        f"mean |tiled - whole| {diff:.2e}"
    )
    print(
        f"  tiled, bf16 + channels_last {t_bf16:7.2f} s  ratio {t_bf16 / t_whole:.2f}x, "
        f"max |bf16 - fp32| {diff16:.2e} (the gbpm global model with bf16=true)"
    )

    grid = RasterMap(np.zeros((args.size, args.size)), 0.25, 0.0, args.size * 0.25)
    rng = np.random.default_rng(1)
    yaw = rng.normal(0, 0.2, 20_000).cumsum()  # a long drive: 0.375 m per 4 Hz record, wandering heading
    steps = np.column_stack([np.cos(yaw), np.sin(yaw)]).cumsum(axis=0) * 0.375 + args.size * 0.125
    t_loop = seconds(lambda: loop_mask(grid, steps, 0.3), 1)
    t_vec = seconds(lambda: coverage_mask(grid, [steps], 0.3), args.repeats)
    same = np.array_equal(loop_mask(grid, steps, 0.3), coverage_mask(grid, [steps], 0.3))
    print(
        f"coverage mask, {len(steps)} points: per-segment loop {t_loop:.3f} s (reference), "
        f"vectorised {t_vec:.3f} s, speed-up {t_loop / t_vec:.1f}x, identical={same}"
    )


if __name__ == "__main__":
    main()
