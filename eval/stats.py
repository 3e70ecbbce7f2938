"""Confidence intervals and tests: every reported figure carries a 95% interval, every paired difference a p-value."""

from __future__ import annotations

import math
from collections.abc import Callable
from statistics import NormalDist

import numpy as np

from hybridnav.errors import HybridnavError


def bootstrap_ci(
    values: np.ndarray,
    stat: Callable[[np.ndarray], float] = np.mean,
    n_boot: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """(estimate, low, high) by the percentile bootstrap over the first axis of `values`.

    Resampling rows (not elements) lets `stat` see paired data, e.g. (pred, label) pairs.
    """
    values = np.asarray(values)
    n = len(values)
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    est = float(stat(values))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    boots = np.array([stat(values[i]) for i in idx], dtype=np.float64)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boots, [alpha, 1.0 - alpha])
    return est, float(lo), float(hi)


def wilson_interval(successes: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Binomial interval that stays inside [0, 1] and is not zero-width at 0/n and n/n, where the normal one and
    the bootstrap collapse to a point; (nan, nan) for no trials."""
    if trials == 0:
        return float("nan"), float("nan")
    if not 0 <= successes <= trials:
        raise HybridnavError(f"wilson interval: {successes} successes out of {trials} trials is impossible")
    z = NormalDist().inv_cdf(0.5 + level / 2.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # exact ends at 0/n and n/n, where rounding would otherwise put the bound a hair past the rate
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return float(low), float(high)


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value: the discordant pairs under H0 are Binomial(a_only + b_only, 1/2).

    Exact rather than the chi-square approximation, because sweeps have few discordant pairs."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(a_only, b_only) + 1))
    return min(1.0, 2.0 * tail / 2.0**n)


def geometric_mean_ci(
    ratios: np.ndarray, n_boot: int = 1000, level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(geometric mean, low, high) of positive ratios: a bootstrap of the mean log, so 2× and ½× cancel."""
    est, lo, hi = bootstrap_ci(np.log(np.asarray(ratios, dtype=np.float64)), n_boot=n_boot, level=level, seed=seed)
    return float(np.exp(est)), float(np.exp(lo)), float(np.exp(hi))


# Student's t quantile t(0.975, df) for small df; beyond the table the Cornish-Fisher expansion is within 0.1%.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)


def t_quantile_975(df: int) -> float:
    if df < 1:
        raise ValueError(f"t quantile needs df >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def t_interval(values: np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high): the 95% Student-t interval of the mean. Across a few training seeds the spread
    between runs is the quantity of interest, and a bootstrap over three values would understate it."""
    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean()) if values.size else float("nan")
    if values.size < 2:
        return mean, mean, mean
    half = t_quantile_975(values.size - 1) * float(values.std(ddof=1)) / math.sqrt(values.size)
    return mean, mean - half, mean + half
