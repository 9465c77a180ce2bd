#!/usr/bin/env python
"""Time to target from fast-preset runs: reads each run's ``eval_history.csv`` (and ``eval.json``).

For every run: frames / training seconds until the deterministic evaluation first reached 90, 95 and 99%
success (evaluation time excluded, as the trainer logs it), the lowest evaluation after the first 99%, the
last evaluation of the budget, the final 1000-episode ``eval.json`` and its mean successful flight length.

    python tools/time_to_target.py runs/fast_snn_seed0 runs/fast_snn_seed1 ...
    python tools/time_to_target.py runs/fast_*_seed* --plot curves.png   # also the evaluation curves
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uav_snn_rl.runfiles import EVAL_HISTORY_CSV, EVAL_JSON  # noqa: E402

MARKS = (0.90, 0.95, 0.99)


def read_history(run: Path) -> list[dict]:
    path = run / EVAL_HISTORY_CSV
    if not path.is_file():
        raise SystemExit(f"error: {path} not found (a run of experiment=fast with logger=csv writes it)")
    with open(path, newline="") as f:
        rows = [
            {"frames": int(r["frames"]), "time": float(r["train_time_s"]), "success": float(r["success_rate"])}
            for r in csv.DictReader(f)
        ]
    if not rows:
        raise SystemExit(f"error: {path} has no evaluations")
    return rows


def summarize(run: Path) -> dict:
    rows = read_history(run)
    out = {"run": run.name, "last": rows[-1]}
    for mark in MARKS:
        out[mark] = next((r for r in rows if r["success"] >= mark), None)
    first99 = out[0.99]
    out["lowest_after_99"] = min(r["success"] for r in rows if r["frames"] >= first99["frames"]) if first99 else None
    ev = run / EVAL_JSON
    if ev.is_file():
        data = json.loads(ev.read_text())
        out["eval"], out["steps"] = data["success_rate"], data.get("mean_steps_success")
    return out


def fmt_hit(r: dict | None) -> str:
    return f"{r['frames'] / 1000:.0f}k / {r['time']:.1f} s" if r else "not reached"


def print_table(rows: list[dict]) -> None:
    print("| run | 90% | 95% | 99% | lowest after first 99% | end of budget | eval.json | flight (successful) |")
    print("|---|---|---|---|---:|---:|---:|---:|")
    for s in rows:
        low = f"{100 * s['lowest_after_99']:.1f}%" if s["lowest_after_99"] is not None else "-"
        last = s["last"]
        ev = f"{100 * s['eval']:.1f}%" if "eval" in s else "-"
        steps = f"{s['steps']:.1f} steps" if s.get("steps") else "-"
        print(
            f"| {s['run']} | {fmt_hit(s[0.90])} | {fmt_hit(s[0.95])} | {fmt_hit(s[0.99])} | {low} | "
            f"{100 * last['success']:.1f}% ({last['frames'] / 1000:.0f}k, {last['time']:.0f} s) | {ev} | {steps} |"
        )


def plot_curves(runs: list[Path], path: Path) -> None:
    """Deterministic success against training seconds, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for run in runs:
        h = read_history(run)
        ax.plot([r["time"] for r in h], [100 * r["success"] for r in h], marker=".", label=run.name)
    ax.axhline(99, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("training time, s (evaluation excluded)")
    ax.set_ylabel("deterministic success, % (1000 episodes)")
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="run directories")
    ap.add_argument("--plot", type=Path, help="write the evaluation curves (success vs training seconds) here")
    args = ap.parse_args()
    print_table([summarize(run) for run in args.runs])
    if args.plot:
        plot_curves(args.runs, args.plot)


if __name__ == "__main__":
    main()
