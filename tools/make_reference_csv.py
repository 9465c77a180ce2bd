#!/usr/bin/env python
"""Build the packaged reference CSV from the reference implementation's text training log.

    python tools/make_reference_csv.py [LOG] [OUT]

LOG defaults to ``../shared/reference/reference_training_log.txt`` (relative to the repository root),
OUT to ``uav_snn_rl/data/reference_training_log.csv``. The parsed rows are checked against the log's own
TRAINING SUMMARY before anything is written, so a format change cannot silently yield a wrong CSV.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uav_snn_rl.reporting.blocks import summary
from uav_snn_rl.reporting.reference import parse_reference_log, parse_reference_summary, write_reference_csv

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_LOG = ROOT.parent / "shared" / "reference" / "reference_training_log.txt"
DEFAULT_OUT = ROOT / "uav_snn_rl" / "data" / "reference_training_log.csv"


def check_against_summary(rows: list[dict], claimed: dict) -> list[str]:
    """Mismatches between the parsed rows and the log's summary, at the summary's two-decimal precision."""
    ours = summary(rows)
    problems = []
    for key in ("episodes", "successes"):
        if key in claimed and ours[key] != claimed[key]:
            problems.append(f"{key}: parsed {ours[key]}, summary says {claimed[key]}")
    scales = {"success_rate": 100.0, "mean_reward": 1.0, "mean_steps": 1.0, "mean_windows_passed": 1.0}
    for key, scale in scales.items():
        if key in claimed and round(ours[key] * scale, 2) != round(claimed[key] * scale, 2):
            problems.append(f"{key}: parsed {ours[key] * scale:.2f}, summary says {claimed[key] * scale:.2f}")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", type=Path, default=DEFAULT_LOG)
    parser.add_argument("out", nargs="?", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if not args.log.is_file():
        print(f"error: reference log {str(args.log)!r} does not exist", file=sys.stderr)
        return 2
    text = args.log.read_text(encoding="utf-8")
    rows = parse_reference_log(text)
    if not rows:
        print(f"error: no episode lines in {str(args.log)!r}", file=sys.stderr)
        return 2
    problems = check_against_summary(rows, parse_reference_summary(text))
    if problems:
        print(f"error: parsed episodes disagree with the log's summary: {'; '.join(problems)}", file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_reference_csv(rows, args.out)
    print(f"{len(rows)} episodes -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
