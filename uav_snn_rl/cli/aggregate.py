"""The tables of many runs. By default a sweep's table, CSV and curves (one line per incomplete run);
with an option, one of the other tables of docs/results.md (markdown on stdout).

    uav-snn-aggregate SWEEP_DIR                       # SWEEP_DIR/aggregate.md, aggregate.csv, aggregate_curves.png
    uav-snn-aggregate --task-table SWEEP_DIR [--train-ranges] [--json]   # the task-family benchmark
    uav-snn-aggregate --online-targets SWEEP_DIR...   # the online preset's targets per seed
    uav-snn-aggregate --time-to-target RUN... [--plot PNG]   # first 90/95/99% of each run's eval history
    uav-snn-aggregate --deploy-table RUN...           # uav-snn-eval policy=nir ... quantize=int8 runs
    uav-snn-aggregate --data-efficiency --group LABEL=RUN[,RUN...] [--reference] [--out PREFIX]
    uav-snn-aggregate --flight-profile CHECKPOINT... [--episodes N] [--every N] [--steps N]
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

from uav_snn_rl.reporting.aggregate import OUTPUTS, AggregateError, aggregate

TABLES = {
    "task_table": "the task-family benchmark table of a sweep (make sweep SWEEP=task_family)",
    "online_targets": "the online preset's targets per seed, for each sweep directory (docs/results.md)",
    "time_to_target": "frames / training seconds until each run's periodic evaluation reached 90, 95, 99%",
    "deploy_table": "the deployment table of uav-snn-eval policy=nir ... quantize=int8 run directories",
    "data_efficiency": "success against environment frames for --group's runs (a figure and a table)",
    "flight_profile": "a trained policy's x-thrust, x-speed and std per step, for each checkpoint",
}


def _parser() -> argparse.ArgumentParser:
    files = "The sweep's files: SWEEP_DIR/{}, {} and {}.".format(*OUTPUTS.values())
    parser = argparse.ArgumentParser(
        prog="uav-snn-aggregate",
        description=__doc__.split("\n\n")[0] + "\n" + files,
        epilog=__doc__.split("\n\n")[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "inputs",
        nargs="*",
        type=Path,
        metavar="PATH",
        help="a sweep directory (multirun/NAME/DATE); with an option, that table's run directories or checkpoints",
    )
    table = parser.add_mutually_exclusive_group()
    for name, text in TABLES.items():
        table.add_argument(
            "--" + name.replace("_", "-"), dest="table", action="store_const", const=name, help=text.replace("%", "%%")
        )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a progress bar on stderr while reading the runs (default: when stderr is a terminal)",
    )
    parser.add_argument(
        "--train-ranges",
        action="store_true",
        help="task table: also each final policy on the "
        "level's training ranges (evaluated once, cached as RUN/eval_train.json)",
    )
    parser.add_argument("--json", action="store_true", help="task table: the rows as one JSON list")
    parser.add_argument("--plot", type=Path, help="time to target: also the curves (success vs training seconds)")
    parser.add_argument("--group", action="append", default=[], help="data efficiency: LABEL=DIR[,DIR...] (globs)")
    parser.add_argument("--reference", action="store_true", help="data efficiency: add the reference log")
    parser.add_argument("--out", default="data_efficiency", help="data efficiency: writes PREFIX.png and PREFIX.md")
    parser.add_argument("--budgets", help="data efficiency: frames at which to read the table (comma-separated)")
    parser.add_argument("--episodes", type=int, default=200, help="flight profile: deterministic episodes, at once")
    parser.add_argument("--every", type=int, default=2, help="flight profile: print every N-th step")
    parser.add_argument("--steps", type=int, default=24, help="flight profile: print steps below this one")
    parser.add_argument("--seed", type=int, default=0, help="flight profile: seeds the start states")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.table != "data_efficiency" and not args.inputs:
        parser.error("give the table's inputs (a sweep directory, run directories or checkpoints)")
    command = {
        None: _sweep,
        "task_table": _task_table,
        "online_targets": _online_targets,
        "time_to_target": _time_to_target,
        "deploy_table": _deploy_table,
        "data_efficiency": _data_efficiency,
        "flight_profile": _flight_profile,
    }[args.table]
    try:
        return command(args)
    except (AggregateError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _one_sweep(args) -> Path:
    if len(args.inputs) != 1:
        raise AggregateError(f"one sweep directory, got {len(args.inputs)}")
    return args.inputs[0]


def _sweep(args) -> int:
    out = aggregate(_one_sweep(args), args.progress, notify=lambda line: print(line, file=sys.stderr))
    for path in out.values():
        print(path)
    return 0


def _directories(dirs: list[Path]) -> list[Path]:
    for d in dirs:
        if not d.is_dir():
            raise AggregateError(f"{str(d)!r} is not a directory")
    return dirs


def _task_table(args) -> int:
    from uav_snn_rl.reporting.task_table import collect, task_tables

    (sweep,) = _directories([_one_sweep(args)])
    rows = collect(sweep, _train_ranges_success if args.train_ranges else None)
    if not rows:
        raise AggregateError(f"no finished runs (eval.json) under {str(sweep)!r}")
    print(json.dumps(rows, indent=1) if args.json else task_tables(rows))
    return 0


def _train_ranges_success(run: Path) -> float:
    """The run's final policy on its level's training ranges, evaluated once and cached beside eval.json."""
    from uav_snn_rl.runfiles import EVAL_TRAIN_JSON, FINAL_CHECKPOINT, TRAIN_RANGES_DIR, read_json

    cached = run / EVAL_TRAIN_JSON
    if not cached.is_file():
        from uav_snn_rl.envs import EnvSpec
        from uav_snn_rl.evaluation.run import evaluate_run

        checkpoint = str(run / FINAL_CHECKPOINT)
        spec = EnvSpec.from_checkpoint(checkpoint, ranges="train")
        out = evaluate_run(run / TRAIN_RANGES_DIR, checkpoint=checkpoint, spec=spec, baselines=False, trajectories=0)
        cached.write_text(json.dumps({k: out[k] for k in ("success_rate", "events", "mean_steps_success")}))
    return read_json(cached, ("success_rate",))["success_rate"]


def _online_targets(args) -> int:
    from uav_snn_rl.reporting.runs import find_runs, group_runs
    from uav_snn_rl.reporting.targets import online_targets_table

    for d in _directories(args.inputs):
        groups, _ = group_runs(find_runs(d, progress=False))
        print("\n".join(online_targets_table(d, groups)) + "\n")
    return 0


def _time_to_target(args) -> int:
    from uav_snn_rl.reporting.figures import plot_success_seconds
    from uav_snn_rl.reporting.targets import time_to_target, time_to_target_table
    from uav_snn_rl.runfiles import read_eval_history

    print("\n".join(time_to_target_table([time_to_target(run) for run in args.inputs])))
    if args.plot:
        plot_success_seconds({run.name: read_eval_history(run) for run in args.inputs}, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def _deploy_table(args) -> int:
    from uav_snn_rl.reporting.deploy_table import deploy_table

    print("\n".join(deploy_table(args.inputs)))
    return 0


def _data_efficiency(args) -> int:
    from uav_snn_rl.reporting.efficiency import BUDGETS, CurveGroup, training_curve
    from uav_snn_rl.reporting.figures import plot_efficiency
    from uav_snn_rl.reporting.reference import REFERENCE_LABEL, load_reference
    from uav_snn_rl.reporting.tables import write_efficiency_table

    groups = [_curve_group(g) for g in args.group]
    if args.reference:
        groups.insert(0, CurveGroup(REFERENCE_LABEL, [training_curve(load_reference())], kind="train"))
    if not groups:
        raise AggregateError("--data-efficiency: give at least one --group or --reference")
    budgets = [int(b) for b in args.budgets.split(",")] if args.budgets else list(BUDGETS)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_efficiency(groups, out.with_suffix(".png"))
    write_efficiency_table(groups, out.with_suffix(".md"), budgets)
    print(out.with_suffix(".md").read_text(), end="")
    print(f"wrote {out.with_suffix('.png')} and {out.with_suffix('.md')}")
    return 0


def _curve_group(text: str):
    """``LABEL=DIR[,DIR...]`` (shell globs allowed): the eval-history curves of one configuration's runs."""
    from uav_snn_rl.reporting.efficiency import CurveGroup, eval_curve

    label, sep, patterns = text.partition("=")
    if not sep or not label or not patterns:
        raise AggregateError(f"--group {text!r}: expected LABEL=DIR[,DIR...] (globs allowed)")
    dirs = sorted({d for p in patterns.split(",") for d in (glob.glob(p) or [p]) if not Path(d).is_file()})
    try:
        return CurveGroup(label, [eval_curve(d) for d in dirs])
    except ValueError as exc:
        raise AggregateError(f"--group {label!r}: {exc}") from None


def _flight_profile(args) -> int:
    from uav_snn_rl.checkpoint import CheckpointError
    from uav_snn_rl.envs import DEFAULT_BODY
    from uav_snn_rl.evaluation.flight_profile import FAST, flight_profile
    from uav_snn_rl.policy import load_actor

    if args.every < 1 or args.steps < 1:
        raise AggregateError("--every and --steps must be >= 1")
    for path in args.inputs:
        try:
            actor, spec, _ = load_actor(str(path))  # the checkpoint's own env: its level and body
        except (CheckpointError, ValueError) as exc:
            raise AggregateError(str(exc)) from None
        prof, params = flight_profile(actor, spec, args.episodes, args.seed), spec.params
        bound = f"a_x <= {params.action_bound:g}" if spec.body == DEFAULT_BODY else f"body={spec.body}"
        print(f"{path}  ({bound}, v_x <= {params.v_max:g})")
        print("| step | flying | a_x | v_x | std_x |")
        print("|---:|---:|---:|---:|---:|")
        for r in prof["rows"][: args.steps : args.every]:
            print(f"| {r['step']} | {r['flying']} | {r['a_x']:.3f} | {r['v_x']:.2f} | {r['std_x']:.2f} |")
        reach, flight = prof["steps_to_95pct_vmax"], prof["mean_steps_success"]
        print(
            f"v_x reached {FAST:.0%} of v_max at step {reach:.1f} on average"
            if reach is not None
            else f"v_x never reached {FAST:.0%} of v_max"
        )
        print(
            f"success {prof['success_rate']:.1%}, successful flights "
            + (f"{flight:.1f} steps" if flight is not None else "none")
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
