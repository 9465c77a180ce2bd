"""Targets read off runs: how soon the periodic evaluations reached 90, 95 and 99% (time to target), and the
online preset's per-seed targets (docs/results.md, "Online preset").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from uav_snn_rl.reporting.runs import Group
from uav_snn_rl.reporting.tables import markdown_row
from uav_snn_rl.runfiles import EVAL_JSON, read_eval, read_eval_history

TARGET_MARKS = (0.90, 0.95, 0.99)  # deterministic success levels whose first evaluation time to target gives

# (metric, threshold, column header); a run meets a target when its value is >= the threshold
ONLINE_TARGETS = (
    ("train_success_pct", 90.0, "training 2001-3000"),
    ("eval_success_pct", 95.0, "final evaluation"),
    ("lowest_after_90_pct", 80.0, "lowest rolling after first 90%"),
    ("lowest_after_90_final_pct", 80.0, "same, final opening only"),
)


def first_hits(history: Sequence[Mapping], marks: Sequence[float] = TARGET_MARKS) -> dict:
    """The first periodic evaluation at or above each mark (None where none is), the last one, and the lowest
    success after the first hit of the highest mark (None without one)."""
    out: dict = {"last": history[-1]}
    for mark in marks:
        out[mark] = next((r for r in history if r["success_rate"] >= mark), None)
    top = out[marks[-1]]
    out["lowest_after_top"] = min(r["success_rate"] for r in history if r["frames"] >= top["frames"]) if top else None
    return out


def time_to_target(run_dir: str | Path) -> dict:
    """first_hits() of a run's eval history, with its final evaluation's success and successful flight length
    when it has an ``eval.json``; a ValueError naming the file without an eval history."""
    run_dir = Path(run_dir)
    out = {"run": run_dir.name, **first_hits(read_eval_history(run_dir))}
    if (run_dir / EVAL_JSON).is_file():
        result = read_eval(run_dir)
        out["eval"], out["steps"] = result["success_rate"], result.get("mean_steps_success")
    return out


def hit_text(row: Mapping | None) -> str:
    """``164k / 41.2 s``: the frames and training seconds of a first hit."""
    return f"{row['frames'] / 1000:.0f}k / {row['train_time_s']:.1f} s" if row else "not reached"


def time_to_target_table(summaries: Sequence[Mapping]) -> list[str]:
    """One markdown row per run: first 90/95/99%, the lowest after 99%, the budget's end, the final evaluation."""
    lines = [
        "| run | 90% | 95% | 99% | lowest after first 99% | end of budget | eval.json | flight (successful) |",
        "|---|---|---|---|---:|---:|---:|---:|",
    ]
    for s in summaries:
        low = f"{100 * s['lowest_after_top']:.1f}%" if s["lowest_after_top"] is not None else "-"
        last = s["last"]
        end = f"{100 * last['success_rate']:.1f}% ({last['frames'] / 1000:.0f}k, {last['train_time_s']:.0f} s)"
        ev = f"{100 * s['eval']:.1f}%" if "eval" in s else "-"
        steps = f"{s['steps']:.1f} steps" if s.get("steps") else "-"
        hits = [hit_text(s[m]) for m in TARGET_MARKS]
        lines.append(markdown_row([s["run"], *hits, low, end, ev, steps]))
    return lines


def _target_cell(value: float | None, threshold: float) -> str:
    if value is None:
        return "- (never 90%)" if threshold == 80.0 else "-"
    return f"{value:.1f}% {'yes' if value >= threshold - 1e-9 else 'no'}"


def online_targets_table(sweep_dir: Path, groups: Sequence[Group]) -> list[str]:
    """Per seed of each group: the four target readings with yes/no, and whether the three stated ones are met."""
    lines = [
        f"### `{sweep_dir}`",
        "",
        "| group | seed | " + " | ".join(f"{h} (>= {t:.0f}%)" for _, t, h in ONLINE_TARGETS) + " | all met |",
        "|---|---:|" + "---:|" * len(ONLINE_TARGETS) + "---|",
    ]
    for g in groups:
        for r in g.runs:
            values = [r.metrics.get(m) for m, _, _ in ONLINE_TARGETS]
            met = all(v is not None and v >= t - 1e-9 for v, (_, t, _) in zip(values, ONLINE_TARGETS[:3]))
            cells = [_target_cell(v, t) for v, (_, t, _) in zip(values, ONLINE_TARGETS)]
            lines.append(f"| `{g.label}` | {r.seed} | " + " | ".join(cells) + f" | {'yes' if met else 'no'} |")
    lines.append("")
    lines.append('"all met": the three targets as stated (the fourth column is a second reading of the third).')
    return lines
