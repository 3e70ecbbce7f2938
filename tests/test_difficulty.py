"""Episode difficulty (BARN-style metrics on a cost raster) and success binned by it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop import difficulty as D
from hybridnav.eval.report.plots import plot_success_vs_difficulty
from hybridnav.eval.stats import wilson_interval
from hybridnav.types import RasterMap

RES = 0.1


def corridor() -> RasterMap:
    """20 m × 10 m at 0.1 m; lethal above y = 7 and below y = 3: a corridor 4 m wide along x, centred on y = 5."""
    data = np.zeros((100, 200))
    data[:30] = 1.0  # y in (7, 10]
    data[70:] = 1.0  # y in [0, 3)
    return RasterMap(data, RES, 0.0, 10.0)


def straight(y: float = 5.0) -> np.ndarray:
    return np.array([[1.0, y], [10.0, y], [19.0, y]])


def test_clearance_in_a_4m_corridor_is_2m_in_the_middle():
    m = D.episode_difficulty(corridor(), straight(), (1.0, 5.0), (19.0, 5.0))
    assert m["clearance_mean_m"] == pytest.approx(2.0, abs=1e-9)
    assert m["clearance_min_m"] == pytest.approx(2.0, abs=1e-9)
    off = D.episode_difficulty(corridor(), straight(5.84), (1.0, 5.84), (19.0, 5.84))  # 1.16 m from the north wall
    assert off["clearance_min_m"] == pytest.approx(1.16, abs=1e-9)


def test_clearance_to_a_single_block_is_euclidean():
    data = np.zeros((100, 100))
    data[40:50, 40:50] = 1.0  # x in [4, 5), y in (5, 6]
    field = D.DifficultyField(RasterMap(data, RES, 0.0, 10.0))
    got = field.clearance(np.array([[4.5, 8.0], [7.0, 5.5], [8.0, 9.0], [4.5, 5.5]]))
    assert got == pytest.approx([2.0, 2.0, math.hypot(3.0, 3.0), 0.0], abs=1e-9)


def test_tortuosity_is_one_when_straight_and_above_one_on_a_detour():
    cost = RasterMap(np.zeros((100, 200)), RES, 0.0, 10.0)
    m = D.episode_difficulty(cost, straight(), (1.0, 5.0), (19.0, 5.0))
    assert m["tortuosity"] == pytest.approx(1.0)
    assert m["route_length_m"] == pytest.approx(18.0)
    detour = np.array([[5.0, 2.0], [10.0, 7.0], [15.0, 2.0]])
    d = D.episode_difficulty(cost, detour, (5.0, 2.0), (15.0, 2.0))
    assert d["tortuosity"] == pytest.approx(math.sqrt(2.0))
    # nothing lethal anywhere: nothing to be near, and no visibility ray ends on an obstacle
    assert math.isnan(m["clearance_mean_m"]) and math.isnan(m["visibility_mean_m"])


def test_barn_ray_metrics_in_the_corridor():
    # at y = 5: rays at ±90° meet a wall after 2 m, at 45°-multiples after 2/sin 45° = 2.83 m; east and west
    # leave the map (BARN drops those from visibility but counts them to the edge in the width)
    m = D.DifficultyField(corridor(), dispersion_radius_m=2.5).episode(straight(), (1.0, 5.0), (19.0, 5.0))
    assert m["characteristic_dimension_mean_m"] == pytest.approx(4.0, abs=2 * RES)
    assert m["visibility_mean_m"] == pytest.approx((4 * 2 * math.sqrt(2) + 2 * 2.0) / 6, abs=RES)
    # within 2.5 m: the 67.5°, 90°, 112.5° rays and their southern mirror: two wall arcs, four transitions
    assert m["dispersion_mean"] == pytest.approx(4.0)
    assert D.episode_difficulty(corridor(), straight(), (1.0, 5.0), (19.0, 5.0))["dispersion_mean"] == 0.0  # 1 m


def test_hazard_share_is_exact_on_a_patch():
    # hazard grid over x in [2, 18], y in [0, 10]: 160 × 100 cells; the corridor within 1 m of y = 5 holds the
    # 20 rows whose centres are 4.05 … 5.95 → 3200 cells, and the segment's round caps fall off the grid
    codes = np.zeros((100, 160), dtype=np.uint8)
    codes[45:50, 20:40] = 1  # 100 cells of tall grass in the corridor
    codes[50:55, 60:80] = 2  # 100 cells of mud in the corridor
    codes[46:51, 100:110] = 3  # a slope: geometric, not counted
    codes[10:15, 20:40] = 1  # grass far outside the corridor
    hazard = RasterMap(codes, RES, 2.0, 10.0)
    m = D.episode_difficulty(corridor(), straight(), (2.0, 5.0), (18.0, 5.0), hazard=hazard, corridor_m=1.0)
    assert m["hazard_share"] == pytest.approx(200 / 3200, abs=1e-12)
    assert math.isnan(D.episode_difficulty(corridor(), straight(), (2.0, 5.0), (18.0, 5.0))["hazard_share"])
    # y = 5 is the northern edge of the mud's rows, so the route crosses 2 m of mud in the 16 m it runs on the grid
    assert m["route_hazard_share"] == pytest.approx(2 / 16, abs=0.01)


def test_no_route_gives_nan_route_metrics_and_keeps_the_rest():
    hazard = RasterMap(np.zeros((100, 200), dtype=np.uint8), RES, 0.0, 10.0)
    m = D.episode_difficulty(corridor(), np.zeros((0, 2)), (1.0, 5.0), (19.0, 5.0), hazard=hazard)
    for key in D.ROUTE_KEYS:
        assert math.isnan(m[key]), key
    assert m["straight_m"] == pytest.approx(18.0)
    assert m["hazard_share"] == 0.0
    assert all(isinstance(v, float) for v in m.values())


def test_a_field_reused_over_episodes_matches_fresh_ones():
    data = np.zeros((100, 200))
    data[20:60, 80:90] = 1.0
    data[50:90, 130:140] = 0.6
    cost = RasterMap(data, RES, 0.0, 10.0)
    hazard = RasterMap((data > 0.5).astype(np.uint8), RES, 0.0, 10.0)
    field = D.DifficultyField(cost, hazard)
    episodes = [
        (np.array([[1.0, 5.0], [7.5, 5.0], [8.5, 1.0], [19.0, 2.0]]), (1.0, 5.0), (19.0, 2.0)),
        (np.array([[2.0, 9.0], [18.0, 9.0]]), (2.0, 9.0), (18.0, 9.0)),
        (np.zeros((0, 2)), (3.0, 3.0), (15.0, 7.0)),
    ]
    for route, s, g in episodes * 2:
        cached = field.episode(route, s, g)
        fresh = D.episode_difficulty(cost, route, s, g, hazard=hazard)
        assert cached.keys() == fresh.keys()
        for k in cached:
            assert cached[k] == fresh[k] or (math.isnan(cached[k]) and math.isnan(fresh[k])), k


@pytest.mark.parametrize(
    "kwargs",
    [
        {"start": (np.nan, 5.0)},
        {"goal": (1.0, 2.0, 3.0)},
        {"route": np.zeros((4, 3))},
        {"route": np.array([[1.0, np.inf], [2, 2]])},
        {"goal": (50.0, 5.0)},
        {"corridor_m": 0.0},
    ],
)
def test_bad_inputs_are_one_line_errors(kwargs):
    args = {"cost": corridor(), "route": straight(), "start": (1.0, 5.0), "goal": (19.0, 5.0)} | kwargs
    with pytest.raises(HybridnavError):
        D.episode_difficulty(**args)


def test_bad_rasters_are_refused():
    with pytest.raises(HybridnavError):
        D.DifficultyField(RasterMap(np.zeros((4, 4, 3)), RES, 0.0, 1.0))
    with pytest.raises(HybridnavError):
        D.DifficultyField(RasterMap(np.full((4, 4), np.nan), RES, 0.0, 1.0))
    with pytest.raises(HybridnavError):
        D.DifficultyField(corridor(), RasterMap(np.zeros((4, 4, 2)), RES, 0.0, 1.0))


def test_wilson_matches_known_values():
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((1 - 0.2775, 1.0), abs=1e-4)
    assert wilson_interval(10, 10)[1] == 1.0  # exact at n/n, not a rounding hair below or above
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(HybridnavError, match="11 successes out of 10 trials is impossible"):
        wilson_interval(11, 10)


def rows() -> list[dict]:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(40):
        c = float(rng.uniform(0.2, 3.0))
        out.append({"agent": "wide", "success": c > 1.0, "clearance_min_m": c})
        out.append({"agent": "narrow", "success": c > 2.0, "clearance_min_m": c})
    out.append({"agent": "wide", "success": False, "clearance_min_m": math.nan})  # no route: left out
    return out


def test_quantile_bins_hold_similar_counts_and_rates_follow_difficulty():
    table = D.success_by_difficulty(rows(), "clearance_min_m", 4)
    assert len(table) == 8 and {t["agent"] for t in table} == {"wide", "narrow"}
    assert [t["n"] for t in table if t["agent"] == "wide"] == [10, 10, 10, 10]
    wide = [t for t in table if t["agent"] == "wide"]
    assert wide[-1]["rate"] == 1.0 and wide[-1]["wilson_low"] == pytest.approx(wilson_interval(10, 10)[0])
    assert all(t["wilson_low"] <= t["rate"] <= t["wilson_high"] for t in table)
    narrow = [t["rate"] for t in table if t["agent"] == "narrow"]
    assert narrow == sorted(narrow) and narrow[0] == 0.0
    edges = D.success_by_difficulty(rows(), "clearance_min_m", [0.0, 1.0, 3.0])
    assert [t["n"] for t in edges if t["agent"] == "wide"] == [
        sum(r["clearance_min_m"] < 1.0 for r in rows() if r["agent"] == "wide"),
        40 - edges[0]["n"],
    ]
    with pytest.raises(HybridnavError):
        D.success_by_difficulty([{"agent": "a", "success": True}], "clearance_min_m", 4)
    with pytest.raises(HybridnavError):
        D.success_by_difficulty([{"success": True, "clearance_min_m": 1.0}], "clearance_min_m", 4)


def test_the_plot_is_written(tmp_path):
    out = plot_success_vs_difficulty(rows(), "clearance_min_m", tmp_path / "s.png", bins=4)
    assert out.stat().st_size > 1000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
