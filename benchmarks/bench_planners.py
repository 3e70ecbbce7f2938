"""Global planners on a 1000×1000 smooth random cost map, against the targets below.

Targets: the exact grid optimum in ≤ 0.3 s; the best OMPL planner within 10 % of that optimal cost
in ≤ 1 s. Prints, per start–goal pair, the grid optimum's time (with scikit-image's MCP_Geometric
and scipy's csgraph Dijkstra as references when installed) and each OMPL planner's cost ratio to
the optimum and wall time at a 1 s budget, then medians over the pairs.

    .venv/bin/python benchmarks/bench_planners.py [--size 1000] [--budget 1.0] [--pairs 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from hybridnav.costmap import CostTransform
from hybridnav.planners.grid import GridAStarPlanner
from hybridnav.registry import create
from hybridnav.types import RasterMap

OMPL = ["ompl-rrtstar", "ompl-informed-rrtstar", "ompl-bitstar", "ompl-prmstar", "ompl-fmtstar", "ompl-rrtconnect"]


def smooth_cost_map(n: int, seed: int = 0) -> RasterMap:
    rng = np.random.default_rng(seed)
    z = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), n / 40)
    p = (z - z.min()) / (z.max() - z.min())
    return CostTransform(weight=1.0, p_lethal=0.2)(RasterMap(p, 1.0, 0.0, float(n)))


def references(cost: RasterMap, s: np.ndarray, g: np.ndarray) -> dict[str, tuple[float, float]]:
    """(seconds, optimal cost) of other exact solvers, where installed (same edge rule up to corner cutting)."""
    out: dict[str, tuple[float, float]] = {}
    (sr, sc), (gr, gc) = (tuple(np.floor(cost.world_to_pixel(p)).astype(int)) for p in (s, g))
    try:
        from skimage.graph import MCP_Geometric

        t = time.perf_counter()
        cum, _ = MCP_Geometric(cost.data, fully_connected=True).find_costs([(sr, sc)], [(gr, gc)])
        out["skimage MCP_Geometric"] = (time.perf_counter() - t, float(cum[gr, gc]))
    except ImportError:
        pass
    try:
        import scipy.sparse as sp
        from scipy.sparse.csgraph import dijkstra

        t = time.perf_counter()
        h, w = cost.shape
        idx = np.arange(h * w).reshape(h, w)
        flat = cost.data.ravel()
        rows, cols, weights = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = idx[0 : h - dr, max(0, -dc) : w - max(0, dc)].ravel()
            b = idx[dr:h, max(0, dc) : w + min(0, dc)].ravel()
            wgt = np.hypot(dr, dc) * 0.5 * (flat[a] + flat[b])
            ok = np.isfinite(wgt)
            rows += [a[ok], b[ok]]
            cols += [b[ok], a[ok]]
            weights += [wgt[ok], wgt[ok]]
        graph = sp.csr_matrix(
            (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w,) * 2
        )
        d = dijkstra(graph, indices=idx[sr, sc], min_only=True)
        out["scipy csgraph dijkstra (incl. graph build)"] = (time.perf_counter() - t, float(d[idx[gr, gc]]))
    except ImportError:
        pass
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--budget", type=float, default=1.0)
    ap.add_argument("--pairs", type=int, default=3)
    args = ap.parse_args()
    n = args.size
    cost = smooth_cost_map(n)
    print(
        f"map {n}x{n} at 1 m, {np.isinf(cost.data).mean():.1%} lethal, cost/m in [1, "
        f"{np.nanmax(cost.data[np.isfinite(cost.data)]):.2f}]"
    )
    grid = GridAStarPlanner()
    grid.plan(cost, np.array([0.5, 0.5]), np.array([1.5, 1.5]), 0.0)  # load the compiled kernel
    rng = np.random.default_rng(1)
    free = np.argwhere(np.isfinite(cost.data))
    pairs = [(np.array([0.5, n - 0.5]), np.array([n - 0.5, 0.5]))]
    while len(pairs) < args.pairs:
        s, g = cost.pixel_to_world(free[rng.choice(len(free), 2, replace=False)])
        if np.linalg.norm(g - s) > 0.5 * n:
            pairs.append((s, g))
    planners = {name: create("global_planner", name) for name in OMPL}
    for p in planners.values():  # first plan of each kind pays one-off set-up; not timed
        p.plan(cost, pairs[0][0], pairs[0][0] + 5.0, 0.05)
    ratios: dict[str, list[float]] = {name: [] for name in OMPL}
    times: dict[str, list[float]] = {name: [] for name in OMPL}
    grid_times = []
    for k, (s, g) in enumerate(pairs):
        runs = []
        for _ in range(3):  # the machine is shared: best of three is the least disturbed figure
            t = time.perf_counter()
            opt = grid.plan(cost, s, g, 0.0)
            runs.append(time.perf_counter() - t)
        grid_times.append(min(runs))
        print(f"\npair {k}: {s.round(1).tolist()} -> {g.round(1).tolist()}, {np.linalg.norm(g - s):.0f} m")
        print(f"  grid-astar (numba A*)  {grid_times[-1]:.3f} s (best of 3)  optimum {opt.cost:.2f}")
        for label, (sec, value) in references(cost, s, g).items():
            print(f"  {label:40s} {sec:.3f} s  optimum {value:.2f}  ({sec / grid_times[-1]:.1f}x grid-astar time)")
        for name, p in planners.items():
            t = time.perf_counter()
            r = p.plan(cost, s, g, args.budget)
            wall = time.perf_counter() - t
            ratio = r.cost / opt.cost if r.found else float("nan")
            ratios[name].append(ratio)
            times[name].append(wall)
            print(f"  {name:24s} {'found' if r.found else 'FAILED':6s} ratio {ratio:.3f}  wall {wall:.3f} s")
    print(f"\nmedian over {len(pairs)} pairs (budget {args.budget} s):")
    print(f"  grid-astar optimum: {statistics.median(grid_times):.3f} s (target <= 0.3 s)")
    for name in OMPL:
        good = [x for x in ratios[name] if x == x]
        med = statistics.median(good) if good else float("nan")
        print(
            f"  {name:24s} success {len(good)}/{len(pairs)}  cost ratio {med:.3f}  wall "
            f"{statistics.median(times[name]):.3f} s"
        )
    best = min(OMPL, key=lambda m: statistics.median([x for x in ratios[m] if x == x] or [float("inf")]))
    print(f"best OMPL planner: {best} (target: within 1.10x of the optimum in <= 1 s)")


if __name__ == "__main__":
    main()
