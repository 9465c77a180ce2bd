"""``uav-snn-aggregate SWEEP_DIR``: the table, CSV and curves of a multi-seed sweep, one line per incomplete run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uav_snn_rl.reporting.aggregate import OUTPUTS, AggregateError, aggregate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="uav-snn-aggregate",
        description="Aggregate a multi-seed sweep: SWEEP_DIR/{}, {} and {}.".format(*OUTPUTS.values()),
    )
    parser.add_argument("sweep_dir", type=Path, help="a Hydra multirun directory (e.g. multirun/default/DATE)")
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a progress bar on stderr while reading the runs (default: when stderr is a terminal)",
    )
    args = parser.parse_args(argv)
    try:
        out = aggregate(args.sweep_dir, args.progress, notify=lambda line: print(line, file=sys.stderr))
    except AggregateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for path in out.values():
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())


if __name__ == "__main__":
    sys.exit(main())
