"""Data efficiency on one axis: success against environment frames, for runs of any protocol.

A run's curve is its periodic deterministic evaluations (``eval_history.csv``: frames, success_rate), held
as a step function (between two evaluations the policy counts as evaluated last); the reference log has no
evaluations, so its curve is its rolling training success (100 episodes) at its cumulative step count. A
group (seeds of one configuration) is the mean and the min-max band of its runs on a common frame grid, up
to the frames its shortest run reached.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from uav_snn_rl.reporting.report import save_figure
from uav_snn_rl.reporting.stats import ROLLING_WINDOW, rolling_mean
from uav_snn_rl.runfiles import EVAL_HISTORY_CSV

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
    path = Path(run_dir) / EVAL_HISTORY_CSV
    if not path.is_file():
        raise ValueError(f"{path} not found: train with train.eval_every=N (> 0) to evaluate periodically")
    with open(path, newline="") as f:
        rows = [(int(r["frames"]), float(r["success_rate"])) for r in csv.DictReader(f)]
    if not rows:
        raise ValueError(f"{path} holds no evaluation")
    frames, success = (np.array(c, dtype=float) for c in zip(*rows))
    return Curve(frames, success)


def training_curve(rows: Sequence[dict], window: int = ROLLING_WINDOW) -> Curve:
    """Rolling training success against cumulative env steps (for a log without evaluations), from the first
    full window of ``window`` episodes on."""
    if len(rows) < window:
        raise ValueError(f"{len(rows)} episodes: fewer than one window of {window}")
    frames = np.cumsum([int(r["steps"]) for r in rows]).astype(float)
    rate = rolling_mean([int(r["success"]) for r in rows], window)
    return Curve(frames[window - 1 :], rate[window - 1 :])


@dataclass
class Group:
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


def table_rows(groups: Sequence[Group], budgets: Sequence[int] = BUDGETS) -> list[list[str]]:
    """Markdown cells per group: seeds, success at each frame budget (mean, min-max over seeds; '-' past the
    shortest run), and the frames at which each seed first reached each of :data:`MARKS`."""
    rows = []
    for g in groups:
        cells = [g.label, str(len(g.curves))]
        for b in budgets:
            v = 100.0 * np.array([c.at(np.array([float(b)]))[0] for c in g.curves])
            if np.isnan(v).any():
                cells.append("-")
            else:
                cells.append(f"{v.mean():.1f}" + (f" ({v.min():.0f}-{v.max():.0f})" if len(v) > 1 else ""))
        for mark in MARKS:
            hits = [c.first_frames(mark) for c in g.curves]
            cells.append(", ".join("-" if h is None else f"{h / 1000:.0f}k" for h in hits))
        rows.append(cells)
    return rows


def write_table(groups: Sequence[Group], path: str | Path, budgets: Sequence[int] = BUDGETS) -> None:
    header = ["", "seeds", *(f"{b // 1000}k frames" for b in budgets), *(f"first {m:.0%} (per seed)" for m in MARKS)]
    lines = ["| " + " | ".join(header) + " |", "|---|---:|" + "---:|" * len(budgets) + "---|" * len(MARKS)]
    lines += ["| " + " | ".join(cells) + " |" for cells in table_rows(groups, budgets)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def _seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n != 1 else "")


def plot_efficiency(groups: Sequence[Group], path: str | Path, title: str = "") -> None:
    """One line per group (mean over seeds) with its min-max band; training-success curves dashed."""
    fig = Figure(figsize=(9.5, 5.4), layout="constrained")
    ax = fig.add_subplot()
    for i, g in enumerate(groups):
        x, mean, low, high = g.band()
        color = f"C{i % 10}"
        style = "--" if g.kind == "train" else "-"
        ax.plot(x / 1000, mean, style, color=color, lw=1.9, label=f"{g.label} ({_seeds(len(g.curves))})")
        if len(g.curves) > 1:
            ax.fill_between(x / 1000, low, high, color=color, alpha=0.07, lw=0)
    ax.set_xlabel("environment frames (thousands)")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or "Deterministic success against environment frames (band: min-max over seeds)")
    save_figure(fig, Path(path))
