#!/usr/bin/env python
"""Success against environment frames for several protocols on one axis: a figure and a table.

Each ``--group LABEL=PATTERN`` is the runs (directories, shell globs allowed, comma-separated) of one
configuration over seeds; a run's curve is its periodic deterministic evaluations (``eval_history.csv``,
written when it trains with ``train.eval_every=N``). ``--reference`` adds the paper's own run from the
packaged reference log, whose only measure is its rolling training success (100 episodes), drawn dashed.

    python tools/data_efficiency.py --reference \\
        --group "paper protocol, SNN=runs/paper/snn_s*" --group "online preset, SNN=runs/online/snn_s*" \\
        --out docs/results/data_efficiency        # writes data_efficiency.png and data_efficiency.md
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uav_snn_rl.reporting.efficiency import (  # noqa: E402
    BUDGETS,
    Group,
    eval_curve,
    plot_efficiency,
    training_curve,
    write_table,
)
from uav_snn_rl.reporting.reference import load_reference  # noqa: E402

REFERENCE_LABEL = "reference log (paper's run, SNN; training success)"


def parse_group(text: str) -> Group:
    label, sep, patterns = text.partition("=")
    if not sep or not label or not patterns:
        raise SystemExit(f"error: --group {text!r}: expected LABEL=DIR[,DIR...] (globs allowed)")
    dirs = sorted({d for p in patterns.split(",") for d in (glob.glob(p) or [p]) if not Path(d).is_file()})
    try:
        return Group(label, [eval_curve(d) for d in dirs])
    except ValueError as exc:
        raise SystemExit(f"error: --group {label!r}: {exc}") from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group", action="append", default=[], help="LABEL=DIR[,DIR...] runs of one configuration")
    ap.add_argument("--reference", action="store_true", help="add the reference log's rolling training success")
    ap.add_argument("--out", default="data_efficiency", help="output prefix: PREFIX.png and PREFIX.md")
    ap.add_argument("--budgets", default=",".join(str(b) for b in BUDGETS), help="frames at which to read the table")
    args = ap.parse_args(argv)
    groups = [parse_group(g) for g in args.group]
    if args.reference:
        groups.insert(0, Group(REFERENCE_LABEL, [training_curve(load_reference())], kind="train"))
    if not groups:
        ap.error("give at least one --group or --reference")
    budgets = [int(b) for b in args.budgets.split(",")]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_efficiency(groups, out.with_suffix(".png"))
    write_table(groups, out.with_suffix(".md"), budgets)
    print(out.with_suffix(".md").read_text(), end="")
    print(f"wrote {out.with_suffix('.png')} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
