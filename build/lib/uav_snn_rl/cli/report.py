"""``uav-snn-report RUN_DIR``: write RUN_DIR/report.md and its figures, print the report's path."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uav_snn_rl.reporting.report import write_report
from uav_snn_rl.runfiles import EPISODES_CSV


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uav-snn-report", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help=f"a training run directory holding {EPISODES_CSV}")
    args = parser.parse_args(argv)
    run_dir: Path = args.run_dir
    if not run_dir.is_dir():
        print(f"error: run directory {str(run_dir)!r} does not exist", file=sys.stderr)
        return 2
    if not (run_dir / EPISODES_CSV).is_file():
        print(f"error: {str(run_dir)!r} has no {EPISODES_CSV} (not a training run directory?)", file=sys.stderr)
        return 2

    try:
        report = write_report(run_dir)
    except ValueError as exc:  # a malformed episodes.csv or eval.json
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
