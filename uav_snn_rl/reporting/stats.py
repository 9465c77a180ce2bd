"""Small statistics for reports: binomial and Student-t intervals, trailing rolling means and the first time a
rolling success rate reaches a level, and their constants."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

Z975 = 1.959963984540054  # the standard normal's 0.975 quantile: two-sided 95% intervals
ROLLING_WINDOW = 100  # episodes in the rolling means of training curves (and of episodes-to-90%)
SUCCESS_THRESHOLD = 0.9  # episodes to reach this rolling training success

# Two-sided 95% Student-t quantiles t_{0.975, df} for df = 1..30; larger df use a Cornish-Fisher expansion.
_T975 = (
    12.7062,
    4.3027,
    3.1824,
    2.7764,
    2.5706,
    2.4469,
    2.3646,
    2.3060,
    2.2622,
    2.2281,
    2.2010,
    2.1788,
    2.1604,
    2.1448,
    2.1314,
    2.1199,
    2.1098,
    2.1009,
    2.0930,
    2.0860,
    2.0796,
    2.0739,
    2.0687,
    2.0639,
    2.0595,
    2.0555,
    2.0518,
    2.0484,
    2.0452,
    2.0423,
)


def wilson_interval(successes: int, n: int, z: float = Z975) -> tuple[float, float]:
    """Wilson score interval for a success rate (95% by default).

    Preferred over the normal approximation because it stays inside [0, 1] and is sensible at 0 or n
    successes, which evaluation runs of a good (or a random) policy hit routinely. With n = 0 nothing is
    known, so the whole range is returned.
    """
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def rolling_mean(values: Sequence[float], window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values; the first ``window - 1`` points average what exists so far.

    The expanding start keeps the curve the same length as the data, so short runs still get a line.
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    x = np.asarray(values, dtype=float)
    csum = np.concatenate(([0.0], np.cumsum(x)))
    idx = np.arange(1, len(x) + 1)
    start = np.maximum(idx - window, 0)
    return (csum[idx] - csum[start]) / (idx - start)


def t_quantile_975(df: int) -> float:
    """t_{0.975, df}, the multiplier of a two-sided 95% Student-t interval."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = Z975
    return (
        z
        + (z**3 + z) / (4 * df)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3)
    )


def mean_ci(values: Sequence[float | None]) -> dict:
    """Mean and 95% Student-t interval of the non-missing values; with one value the interval is the value."""
    xs = [float(v) for v in values if v is not None]
    n = len(xs)
    if n == 0:
        return {"mean": None, "low": None, "high": None, "n": 0}
    mean = sum(xs) / n
    if n == 1:
        return {"mean": mean, "low": mean, "high": mean, "n": 1}
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    half = t_quantile_975(n - 1) * sd / math.sqrt(n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}


def episodes_to_threshold(
    rows: Sequence[Mapping], window: int = ROLLING_WINDOW, threshold: float = SUCCESS_THRESHOLD
) -> int | None:
    """First episode whose trailing full window of ``window`` episodes has success rate >= threshold."""
    if len(rows) < window:
        return None
    rate = rolling_mean([int(r["success"]) for r in rows], window)
    hits = np.nonzero(rate[window - 1 :] >= threshold - 1e-9)[0]
    return int(rows[window - 1 + int(hits[0])]["episode"]) if hits.size else None


def lowest_after_threshold(
    rows: Sequence[Mapping], window: int = ROLLING_WINDOW, threshold: float = SUCCESS_THRESHOLD
) -> float | None:
    """The lowest rolling training success (%) over full windows from the first one >= threshold to the end
    (None if none reached it): how far a run falls back after it first flew well."""
    if len(rows) < window:
        return None
    rate = rolling_mean([int(r["success"]) for r in rows], window)[window - 1 :]
    hits = np.nonzero(rate >= threshold - 1e-9)[0]
    return 100.0 * float(rate[int(hits[0]) :].min()) if hits.size else None
