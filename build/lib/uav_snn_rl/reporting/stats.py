"""Small statistics for reports: a binomial confidence interval and a trailing rolling mean, and their constants."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z975 = 1.959963984540054  # the standard normal's 0.975 quantile: two-sided 95% intervals
ROLLING_WINDOW = 100  # episodes in the rolling means of training curves (and of episodes-to-90%)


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
