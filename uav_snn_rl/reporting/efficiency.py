"""Data efficiency on one axis: success against environment frames, for runs of any protocol.

A run's curve is its periodic deterministic evaluations (``eval_history.csv``: frames, success_rate), held
as a step function (between two evaluations the policy counts as evaluated last); the reference log has no
evaluations, so its curve is its rolling training success (100 episodes) at its cumulative step count. A
group (seeds of one configuration) is the mean and the min-max band of its runs on a common frame grid, up
to the frames its shortest run reached.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uav_snn_rl.reporting.stats import ROLLING_WINDOW, rolling_mean
from uav_snn_rl.runfiles import read_eval_history

BUDGETS = (25_000, 50_000, 75_000, 100_000, 150_000, 200_000, 300_000)  # frames at which the table reads each group
MARKS = (0.90, 0.95)  # success levels whose first frame the table gives


@dataclass
class Curve:
    frames: np.ndarray  # increasing
    success: np.ndarray  # fraction in [0, 1] at those frames

    def at(self, grid: np.ndarray) -> np.ndarray:
        """The step function at ``grid``: the last point at or before each frame (NaN before the first and
        after the last point)."""
        idx = np.searchsorted(self.frames, grid, side="right") - 1
        out = np.where(idx >= 0, self.success[np.clip(idx, 0, None)], np.nan)
        return np.where(grid > self.frames[-1], np.nan, out)

    def first_frames(self, level: float) -> float | None:
        hits = np.nonzero(self.success >= level - 1e-9)[0]
        return float(self.frames[hits[0]]) if hits.size else None


def eval_curve(run_dir: str | Path) -> Curve:
    """A run's periodic deterministic evaluations; ValueError when it has none (train.eval_every=0)."""
    return history_curve(read_eval_history(run_dir))


def history_curve(history: Sequence[dict]) -> Curve:
    """The curve of eval-history rows (``runfiles.read_eval_history``)."""
    frames = np.array([r["frames"] for r in history], dtype=float)
    return Curve(frames, np.array([r["success_rate"] for r in history], dtype=float))


def training_curve(rows: Sequence[dict], window: int = ROLLING_WINDOW) -> Curve:
    """Rolling training success against cumulative env steps (for a log without evaluations), from the first
    full window of ``window`` episodes on."""
    if len(rows) < window:
        raise ValueError(f"{len(rows)} episodes: fewer than one window of {window}")
    frames = np.cumsum([int(r["steps"]) for r in rows]).astype(float)
    rate = rolling_mean([int(r["success"]) for r in rows], window)
    return Curve(frames[window - 1 :], rate[window - 1 :])


@dataclass
class CurveGroup:
    label: str
    curves: list[Curve]
    kind: str = "eval"  # eval: deterministic evaluations | train: rolling training success

    def band(self, points: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(frames, mean, min, max) of the group's success (%) on a grid up to its shortest run's last frame."""
        end = min(c.frames[-1] for c in self.curves)
        start = max(c.frames[0] for c in self.curves)
        grid = np.linspace(start, end, points)
        values = 100.0 * np.stack([c.at(grid) for c in self.curves])
        return grid, values.mean(0), values.min(0), values.max(0)
