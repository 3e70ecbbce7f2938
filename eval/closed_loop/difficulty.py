"""Measured episode difficulty in the spirit of BARN, and success rates binned by it.

Straight-line distance bands say little about why an episode is hard: a 30 m goal across open grass
is easier than a 10 m goal through a 1.5 m gap. BARN (Perille, Truong, Xiao, Stone, "Benchmarking
Metric Ground Navigation", IEEE SSRR 2020, arXiv:2008.13315) ranks worlds by five metrics averaged
along the optimal path; this module computes raster versions of them per episode (start, goal, world)
from the ground-truth cost grid, plus what BARN cannot see: non-geometric hazards. Definitions and
how each departs from BARN's are in docs/difficulty.md.

Only numpy, OpenCV and matplotlib (lazily) are imported, so the module runs wherever the harness does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from hybridnav.costmap import cells_to_lethal
from hybridnav.errors import HybridnavError
from hybridnav.eval.stats import wilson_interval
from hybridnav.types import RasterMap

HAZARD_NON_GEOMETRIC = (1, 2)  # tall grass (looks like an obstacle, drivable), deep mud/water (looks flat, lethal)
N_RAYS = 16  # BARN's dispersion uses 16 rays; every second one gives its 8 visibility rays and 4 width axes
ROUTE_KEYS = (
    "route_length_m",
    "tortuosity",
    "clearance_mean_m",
    "clearance_min_m",
    "visibility_mean_m",
    "dispersion_mean",
    "characteristic_dimension_mean_m",
    "route_cost_mean",
    "route_hazard_share",
)

METRIC_LABELS = {
    "straight_m": "straight-line start-goal distance (m)",
    "route_length_m": "optimal route length (m)",
    "tortuosity": "tortuosity: route length / chord (-)",
    "clearance_mean_m": "mean clearance along the route (m)",
    "clearance_min_m": "minimum clearance along the route (m)",
    "visibility_mean_m": "mean visibility along the route (m)",
    "dispersion_mean": "mean dispersion along the route (transitions of 16 rays)",
    "characteristic_dimension_mean_m": "mean characteristic dimension along the route (m)",
    "route_cost_mean": "mean ground cost along the route (0-1)",
    "hazard_share": "hazard share of the start-goal corridor (fraction)",
    "route_hazard_share": "hazard share of the route (fraction)",
}


def _point(xy: Any, name: str) -> np.ndarray:
    p = np.asarray(xy, dtype=np.float64)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise HybridnavError(f"difficulty: {name} must be a finite (x, y) pair in metres, got {xy!r}")
    return p


def _polyline(route: Any) -> np.ndarray:
    r = np.asarray(route, dtype=np.float64)
    if r.size == 0:
        return np.zeros((0, 2))
    if r.ndim != 2 or r.shape[1] != 2 or not np.isfinite(r).all():
        raise HybridnavError(f"difficulty: route must be a finite (N, 2) array of metres, got shape {r.shape}")
    return r


def _densify(route: np.ndarray, step: float) -> np.ndarray:
    """Points every ≤ `step` along the polyline, vertices kept, so no cell along the route is skipped."""
    if len(route) < 2:
        return route.copy()
    seg = np.diff(route, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step)).astype(np.int64)
    which = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.vstack([route[which] + seg[which] * frac[:, None], route[-1:]])


def _arc_weights(pts: np.ndarray) -> np.ndarray:
    """Trapezoid weights, so route means are per metre, not per vertex (planners cluster vertices at turns)."""
    if len(pts) < 2:
        return np.ones(len(pts))
    ds = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    w = np.zeros(len(pts))
    w[:-1] += ds / 2
    w[1:] += ds / 2
    return w if w.sum() > 0 else np.ones(len(pts))


def _wmean(values: np.ndarray, w: np.ndarray) -> float:
    ok = np.isfinite(values)
    if not ok.any() or w[ok].sum() <= 0:
        return math.nan
    return float(np.sum(values[ok] * w[ok]) / np.sum(w[ok]))


class DifficultyField:
    """Per-world precomputation (lethal mask, distance transforms, nearest-lethal labels), built once.

    A world hosts many episodes; the distance transforms are the only costly step, so the harness should
    keep one field per world and call `episode` for each (start, goal, route). Geometry comes from the
    cost raster alone (cells with cost ≥ `lethal_at`): the ground-truth cost already marks mud lethal,
    and keeping the hazard raster out of it makes clearance independent of whether a hazard raster exists.
    """

    def __init__(
        self, cost: RasterMap, hazard: RasterMap | None = None, lethal_at: float = 1.0, dispersion_radius_m: float = 1.0
    ) -> None:
        data = np.asarray(cost.data)
        if data.ndim != 2 or min(data.shape) == 0:
            raise HybridnavError(f"difficulty: the cost raster must be a non-empty (H, W) array, got {data.shape}")
        if np.isnan(data).any():
            raise HybridnavError("difficulty: the cost raster holds NaN; ground-truth cost must be known everywhere")
        if not (cost.resolution > 0 and math.isfinite(cost.resolution)):
            raise HybridnavError(f"difficulty: cost resolution must be a positive number, got {cost.resolution}")
        if hazard is not None and np.asarray(hazard.data).ndim != 2:
            raise HybridnavError(f"difficulty: the hazard raster must be (H, W) codes, got {hazard.data.shape}")
        if not (dispersion_radius_m > 0 and math.isfinite(dispersion_radius_m)):
            raise HybridnavError(f"difficulty: dispersion_radius_m must be positive, got {dispersion_radius_m}")
        self.cost, self.hazard = cost, hazard
        self.res = float(cost.resolution)
        self.dispersion_radius_m = float(dispersion_radius_m)
        self.lethal = data >= lethal_at
        self.has_lethal = bool(self.lethal.any())
        free = (~self.lethal).astype(np.uint8)
        # Exact centre-to-centre distance (cells): a safe lower bound for the ray steps.
        self.edt = cells_to_lethal(self.lethal)
        if self.has_lethal:
            # Which lethal cell is nearest to each cell centre; clearance is measured to that cell's square.
            _, labels = cv2.distanceTransformWithLabels(
                free, cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL
            )
            rr, cc = np.nonzero(self.lethal)
            lut = np.zeros((int(labels.max()) + 1, 2), dtype=np.int32)
            lut[labels[rr, cc]] = np.stack([rr, cc], axis=1)
            self.nearest = lut[labels]  # (H, W, 2) row, col of a nearest lethal cell
        else:
            self.nearest = None
        angles = np.arange(N_RAYS) * (2 * math.pi / N_RAYS)  # 0 = east, counter-clockwise
        self.dirs_rc = np.stack([-np.sin(angles), np.cos(angles)], axis=1)  # per cell, north-up raster

    # ------------------------------------------------------------------ geometry
    def _cells(self, pts: np.ndarray, name: str) -> np.ndarray:
        """Continuous (row, col) of points; more than a cell off the map is a caller error, not a metric."""
        rc = self.cost.world_to_pixel(pts)
        h, w = self.lethal.shape
        if ((rc < -1) | (rc > np.array([h + 1, w + 1]))).any():
            raise HybridnavError(f"difficulty: {name} lies off the cost raster (extent {self.cost.extent})")
        return np.clip(rc, 0, np.array([h, w]) - 1e-9)

    def clearance(self, pts: np.ndarray) -> np.ndarray:
        """Metres from each point to the nearest lethal cell's square (0 inside one, NaN if none exists).

        Candidates are the lethal cells nearest to the centres of the point's cell and its 8 neighbours,
        which makes the distance exact at straight walls rather than off by up to half a cell.
        """
        rc = self._cells(np.asarray(pts, dtype=np.float64).reshape(-1, 2), "a route point")
        if self.nearest is None:
            return np.full(len(rc), np.nan)
        h, w = self.lethal.shape
        cell = np.floor(rc).astype(np.int64)
        best = np.full(len(rc), np.inf)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r = np.clip(cell[:, 0] + dr, 0, h - 1)
                c = np.clip(cell[:, 1] + dc, 0, w - 1)
                lr, lc = self.nearest[r, c, 0], self.nearest[r, c, 1]
                gap_r = np.maximum(0.0, np.maximum(lr - rc[:, 0], rc[:, 0] - (lr + 1)))
                gap_c = np.maximum(0.0, np.maximum(lc - rc[:, 1], rc[:, 1] - (lc + 1)))
                best = np.minimum(best, np.hypot(gap_r, gap_c))
        best[self.lethal[cell[:, 0], cell[:, 1]]] = 0.0
        return best * self.res

    def cast(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, 16) distances (m) along 16 rays to the first lethal cell or the map edge, and whether it was lethal.

        Sphere tracing on the distance transform: a ray jumps by its guaranteed free distance, so open
        ground costs a few steps; near obstacles it walks cell by cell, so a grazed corner still stops it.
        """
        rc0 = self._cells(np.asarray(pts, dtype=np.float64).reshape(-1, 2), "a ray origin")
        h, w = self.lethal.shape
        o = np.repeat(rc0, N_RAYS, axis=0)
        d = np.tile(self.dirs_rc, (len(rc0), 1))
        t_exit = np.full(len(o), np.inf)
        for axis, size in ((0, h), (1, w)):  # slab test: where each ray leaves the raster
            step_in = d[:, axis]
            pos, neg = step_in > 1e-12, step_in < -1e-12
            t_exit[pos] = np.minimum(t_exit[pos], (size - o[pos, axis]) / step_in[pos])
            t_exit[neg] = np.minimum(t_exit[neg], -o[neg, axis] / step_in[neg])
        t = np.zeros(len(o))
        dist = t_exit.copy()
        hit = np.zeros(len(o), dtype=bool)
        active = np.arange(len(o))
        for _ in range(2 * (h + w) + 4):  # every step enters a new cell, and a ray crosses at most h + w of them
            if len(active) == 0:
                break
            p = o[active] + t[active, None] * d[active]
            r = np.clip(np.floor(p[:, 0]).astype(np.int64), 0, h - 1)
            c = np.clip(np.floor(p[:, 1]).astype(np.int64), 0, w - 1)
            out = t[active] >= t_exit[active]
            leth = ~out & self.lethal[r, c]
            dist[active[leth]] = t[active[leth]]
            hit[active[leth]] = True
            go = ~(out | leth)
            pg, dg = p[go], d[active[go]]
            with np.errstate(divide="ignore", invalid="ignore"):  # distance to the next grid line, per axis
                to_line = np.where(dg > 0, (np.floor(pg) + 1 - pg) / dg, (pg - np.floor(pg)) / -dg)
            to_line = np.where(np.abs(dg) > 1e-12, to_line, np.inf).min(axis=1) + 1e-7
            # free jump (1.5 > √2: a point and a cell both off-centre), else into the next cell, none skipped
            step = np.maximum(self.edt[r[go], c[go]] - 1.5, to_line)
            t[active[go]] = np.minimum(t[active[go]] + step, t_exit[active[go]])
            active = active[go]
        return dist.reshape(-1, N_RAYS) * self.res, hit.reshape(-1, N_RAYS)

    def ray_metrics(self, pts: np.ndarray) -> dict[str, np.ndarray]:
        """BARN's per-cell visibility, dispersion and characteristic dimension at each point."""
        dist, hit = self.cast(pts)
        eight = slice(0, N_RAYS, 2)
        seen = np.where(hit[:, eight], dist[:, eight], np.nan)  # BARN drops rays that leave the map
        n_seen = np.isfinite(seen).sum(axis=1)
        visibility = np.where(n_seen > 0, np.nansum(seen, axis=1) / np.maximum(n_seen, 1), np.nan)
        wall = hit & (dist <= self.dispersion_radius_m)
        dispersion = (wall != np.roll(wall, 1, axis=1)).sum(axis=1).astype(np.float64)
        half = N_RAYS // 2
        widths = dist[:, 0:half:2] + dist[:, half::2]  # 0°, 45°, 90°, 135° axes, both ways (to the edge too)
        return {"visibility": visibility, "dispersion": dispersion, "char_dim": widths.min(axis=1)}

    # ------------------------------------------------------------------ hazards
    def hazard_share(self, start: np.ndarray, goal: np.ndarray, corridor_m: float) -> float:
        """Share of hazard cells (centres within corridor_m of the start-goal segment) coded 1 or 2.

        NaN without a hazard raster: absent data is not evidence of no hazard. Measured on the hazard
        raster's own grid, which need not match the cost raster's.
        """
        if self.hazard is None:
            return math.nan
        hz = self.hazard
        h, w = hz.shape
        lo = np.minimum(start, goal) - corridor_m
        hi = np.maximum(start, goal) + corridor_m
        r0, c0 = np.floor(hz.world_to_pixel(np.array([lo[0], hi[1]]))).astype(np.int64)
        r1, c1 = np.floor(hz.world_to_pixel(np.array([hi[0], lo[1]]))).astype(np.int64)
        r0, c0, r1, c1 = max(r0, 0), max(c0, 0), min(r1, h - 1), min(c1, w - 1)
        if r0 > r1 or c0 > c1:
            return math.nan
        rr, cc = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
        centres = hz.pixel_to_world(np.stack([rr, cc], axis=-1))
        seg = goal - start
        u = np.clip(((centres - start) @ seg) / max(float(seg @ seg), 1e-18), 0.0, 1.0)
        inside = np.linalg.norm(centres - (start + u[..., None] * seg), axis=-1) <= corridor_m + 1e-9
        if not inside.any():
            return math.nan
        codes = np.asarray(hz.data)[r0 : r1 + 1, c0 : c1 + 1][inside]
        return float(np.isin(codes, HAZARD_NON_GEOMETRIC).mean())

    # ------------------------------------------------------------------ one episode
    def episode(self, route: Any, start: Any, goal: Any, corridor_m: float = 2.0) -> dict[str, float]:
        """All metrics of one episode; route metrics are NaN when there is no route (empty polyline)."""
        s, g = _point(start, "start"), _point(goal, "goal")
        if not (corridor_m > 0 and math.isfinite(corridor_m)):
            raise HybridnavError(f"difficulty: corridor_m must be a positive number of metres, got {corridor_m}")
        self._cells(np.stack([s, g]), "the start or goal")
        r = _polyline(route)
        out = {
            "straight_m": float(np.linalg.norm(g - s)),
            **{k: math.nan for k in ROUTE_KEYS},
            "hazard_share": self.hazard_share(s, g, corridor_m),
        }
        if len(r) == 0:
            return out
        pts = _densify(r, self.res)
        wts = _arc_weights(pts)
        length = float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum())
        chord = float(np.linalg.norm(r[-1] - r[0]))
        clear = self.clearance(pts)
        rays = self.ray_metrics(pts)
        out.update(
            {
                "route_length_m": length,
                "tortuosity": length / chord if chord > 1e-9 else math.nan,
                "clearance_mean_m": _wmean(clear, wts),
                "clearance_min_m": float(np.min(clear)) if np.isfinite(clear).all() else math.nan,
                "visibility_mean_m": _wmean(rays["visibility"], wts),
                "dispersion_mean": _wmean(rays["dispersion"], wts),
                "characteristic_dimension_mean_m": _wmean(rays["char_dim"], wts),
                "route_cost_mean": _wmean(self.cost.sample(pts), wts),
            }
        )
        if self.hazard is not None:
            codes = self.hazard.sample(pts)  # NaN off the hazard grid: those points are left out
            out["route_hazard_share"] = _wmean(
                np.where(np.isnan(codes), np.nan, np.isin(codes, HAZARD_NON_GEOMETRIC)), wts
            )
        return out


def episode_difficulty(
    cost: RasterMap,
    route: Any,
    start: Any,
    goal: Any,
    hazard: RasterMap | None = None,
    corridor_m: float = 2.0,
    dispersion_radius_m: float = 1.0,
) -> dict[str, float]:
    """One episode's difficulty without keeping a field; use `DifficultyField` for many episodes per world."""
    return DifficultyField(cost, hazard, dispersion_radius_m=dispersion_radius_m).episode(
        route, start, goal, corridor_m
    )


# ---------------------------------------------------------------------- success by difficulty
def _metric(row: Mapping[str, Any], metric: str) -> float:
    v = row.get(metric)
    try:
        return float(v) if v is not None else math.nan
    except (TypeError, ValueError):
        raise HybridnavError(f"difficulty: {metric}={v!r} is not a number") from None


def success_by_difficulty(
    rows: Sequence[Mapping[str, Any]], metric: str, bins: int | Sequence[float] = 4
) -> list[dict[str, Any]]:
    """Success per agent and difficulty bin, with Wilson 95 % intervals.

    An int `bins` cuts at quantiles of the metric over all rows, so bins hold similar numbers of episodes
    and no bin is a 2-episode outlier; tied quantiles merge, so fewer bins can come back. A sequence gives
    the edges. Rows whose metric is missing or NaN (no route) are left out. Every agent gets every bin,
    n = 0 included, so tables line up.
    """
    for row in rows:
        if "agent" not in row or "success" not in row:
            raise HybridnavError(f"difficulty: every row needs 'agent' and 'success', got keys {sorted(row)}")
    vals = np.array([_metric(r, metric) for r in rows], dtype=np.float64)
    keep = np.isfinite(vals)
    if not keep.any():
        raise HybridnavError(f"difficulty: no row has a finite {metric!r}")
    if isinstance(bins, (int, np.integer)):
        if bins < 1:
            raise HybridnavError(f"difficulty: bins must be ≥ 1, got {bins}")
        edges = np.unique(np.quantile(vals[keep], np.linspace(0, 1, int(bins) + 1)))
        if len(edges) == 1:
            edges = np.array([edges[0], edges[0]])
    else:
        edges = np.asarray(bins, dtype=np.float64)
        if edges.ndim != 1 or len(edges) < 2 or not np.isfinite(edges).all() or (np.diff(edges) <= 0).any():
            raise HybridnavError(f"difficulty: bin edges must be ≥ 2 finite increasing numbers, got {bins!r}")
        keep &= (vals >= edges[0]) & (vals <= edges[-1])
    which = np.clip(np.searchsorted(edges, vals, side="right") - 1, 0, len(edges) - 2)  # last bin closed
    agents = list(dict.fromkeys(str(r["agent"]) for r in rows))
    names = np.array([str(r["agent"]) for r in rows])
    ok = np.array([bool(r["success"]) for r in rows])
    out = []
    for agent in agents:
        for b in range(len(edges) - 1):
            inbin = keep & (which == b)
            sel = inbin & (names == agent)
            n, k = int(sel.sum()), int(ok[sel].sum())
            lo, hi = wilson_interval(k, n)
            out.append(
                {
                    "agent": agent,
                    "bin": b,
                    "low": float(edges[b]),
                    "high": float(edges[b + 1]),
                    "median": float(np.median(vals[inbin])) if inbin.any() else math.nan,
                    "n": n,
                    "successes": k,
                    "rate": k / n if n else math.nan,
                    "wilson_low": lo,
                    "wilson_high": hi,
                }
            )
    return out
