"""Small statistics for reports: Wilson (one evaluation's success rate) and percentile-bootstrap (a mean over
seeds) intervals, both inside the quantity's range; trailing rolling means and the first time a rolling success
rate reaches a level, and their constants."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

Z975 = 1.959963984540054  # the standard normal's 0.975 quantile: two-sided 95% intervals
ROLLING_WINDOW = 100  # episodes in the rolling means of training curves (and of episodes-to-90%)
SUCCESS_THRESHOLD = 0.9  # episodes to reach this rolling training success

BOOTSTRAP_EXACT_MAX = 6  # up to this many values the bootstrap enumerates all n^n resamples
BOOTSTRAP_SAMPLES = 10_000  # resamples drawn (generator seed BOOTSTRAP_SEED) above BOOTSTRAP_EXACT_MAX values
BOOTSTRAP_SEED = 0
INTERVAL_METHOD = (  # how mean_ci's interval is made, in words, for the tables that print it
    "95% percentile bootstrap of the mean over seeds (all n^n resamples for n <= 6, else 10,000 with seed 0; "
    "it stays within the seeds' lowest and highest values)"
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


def bootstrap_means(xs: Sequence[float]) -> np.ndarray:
    """The means of the bootstrap resamples of ``xs``: every one of the n^n ordered resamples for n <=
    :data:`BOOTSTRAP_EXACT_MAX`, else :data:`BOOTSTRAP_SAMPLES` drawn with the fixed seed (deterministic either way)."""
    x = np.asarray(xs, dtype=float)
    n = len(x)
    if n <= BOOTSTRAP_EXACT_MAX:
        index = np.indices((n,) * n).reshape(n, -1).T  # every ordered resample, one row each
    else:
        index = np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, size=(BOOTSTRAP_SAMPLES, n))
    return x[index].mean(axis=1)


def mean_ci(values: Sequence[float | None]) -> dict:
    """Mean and 95% percentile-bootstrap interval (:data:`INTERVAL_METHOD`) of the non-missing values: the 2.5%
    and 97.5% points of the resample means (inverted CDF: the lowest mean whose share of resamples at or below it
    reaches the level), within [min, max] of the values; with one value the interval is the value."""
    xs = [float(v) for v in values if v is not None]
    n = len(xs)
    if n == 0:
        return {"mean": None, "low": None, "high": None, "n": 0}
    mean = sum(xs) / n
    if n == 1:
        return {"mean": mean, "low": mean, "high": mean, "n": 1}
    low, high = np.quantile(bootstrap_means(xs), [0.025, 0.975], method="inverted_cdf")
    lo, hi = min(xs), max(xs)  # a resample's mean can leave [min, max] by a rounding only
    return {"mean": mean, "low": min(max(float(low), lo), hi), "high": min(max(float(high), lo), hi), "n": n}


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
