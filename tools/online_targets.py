#!/usr/bin/env python
"""The online-learning targets per seed, for the runs of one or more sweep directories (markdown on stdout).

Targets (docs/results.md, "Online preset"): training success >= 90% in episodes 2001-3000, final deterministic
evaluation >= 95% (RUN/eval.json, 1000 episodes), and after a run first reaches 90% rolling success (100
episodes) it never falls below 80%, read two ways: over all episodes (the target as stated) and over the
episodes at the final opening only (after the curriculum). Runs are grouped as ``uav-snn-aggregate`` groups them.

    python tools/online_targets.py runs/sweep_online runs/sweep_paper
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uav_snn_rl.reporting.aggregate import find_runs, group_runs  # noqa: E402

# (metric, threshold, column header); a run meets a target when its value is >= the threshold
TARGETS = (
    ("train_success_pct", 90.0, "training 2001-3000"),
    ("eval_success_pct", 95.0, "final evaluation"),
    ("lowest_after_90_pct", 80.0, "lowest rolling after first 90%"),
    ("lowest_after_90_final_pct", 80.0, "same, final opening only"),
)


def cell(value: float | None, threshold: float) -> str:
    if value is None:
        return "- (never 90%)" if threshold == 80.0 else "-"
    return f"{value:.1f}% {'yes' if value >= threshold - 1e-9 else 'no'}"


def table(sweep_dir: Path) -> list[str]:
    runs = find_runs(sweep_dir, progress=False)
    groups, _ = group_runs(runs)
    lines = [
        f"### `{sweep_dir}`",
        "",
        "| group | seed | " + " | ".join(f"{h} (>= {t:.0f}%)" for _, t, h in TARGETS) + " | all met |",
        "|---|---:|" + "---:|" * len(TARGETS) + "---|",
    ]
    for g in groups:
        for r in g.runs:
            values = [r.metrics.get(m) for m, _, _ in TARGETS]
            met = all(v is not None and v >= t - 1e-9 for v, (_, t, _) in zip(values, TARGETS[:3]))
            cells = [cell(v, t) for v, (_, t, _) in zip(values, TARGETS)]
            lines.append(f"| `{g.label}` | {r.seed} | " + " | ".join(cells) + f" | {'yes' if met else 'no'} |")
    lines.append("")
    lines.append('"all met": the three targets as stated (the fourth column is a second reading of the third).')
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dirs", nargs="+", type=Path)
    args = ap.parse_args(argv)
    for d in args.sweep_dirs:
        if not d.is_dir():
            raise SystemExit(f"error: {d} is not a directory")
        print("\n".join(table(d)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
