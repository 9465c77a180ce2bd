"""The task-family benchmark table of a sweep (``make sweep SWEEP=task_family``; docs/results.md, "Task family").

Each run directory's ``eval.json`` is its final deterministic evaluation (1000 episodes of the level's
held-out ranges, the layout planner and random beside it); ``eval_history.csv`` its periodic held-out
evaluations. "Frames / s to its final level": the first periodic evaluation within 1 point of the final
one, with the training seconds until then (evaluation time excluded).
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from uav_snn_rl.envs.spec import DEFAULT_BODY
from uav_snn_rl.reporting.tables import markdown_row
from uav_snn_rl.runfiles import EVAL_HISTORY_CSV, EVAL_JSON, read_eval, read_eval_history

LEVEL_ORDER = ("paper", "offsets", "shapes", "corridor", "wind", "full")


def _key(run: Path) -> dict:
    return dict(kv.split("=", 1) for kv in run.name.split(",") if "=" in kv)


def _time_to_final(run: Path, final: float) -> tuple[int | None, float | None]:
    """The first periodic evaluation within 1 point of the final one: its frames and training seconds."""
    if not (run / EVAL_HISTORY_CSV).is_file():
        return None, None
    for row in read_eval_history(run):
        if row["success_rate"] >= final - 0.01:
            return row["frames"], row["train_time_s"]
    return None, None


def collect(sweep: Path, train_ranges_success: Callable[[Path], float] | None = None) -> list[dict]:
    """One row per finished run (an ``eval.json``) under ``sweep``; ``train_ranges_success(run)``, when given,
    is the final policy's success on the level's training ranges."""
    rows = []
    for run in sorted(p for p in sweep.iterdir() if p.is_dir() and (p / EVAL_JSON).is_file()):
        k, ev = _key(run), read_eval(run)
        frames, seconds = _time_to_final(run, ev["success_rate"])
        energy = ev.get("energy", {})
        rows.append(
            {
                "run": run.name,
                "level": ev.get("task") or k.get("task", "paper"),
                "model": k.get("model", "snn"),
                "seed": int(k.get("seed", -1)),
                "success": ev["success_rate"],
                "events": ev["events"],
                "steps_success": ev["mean_steps_success"],
                "body": ev.get("body") or DEFAULT_BODY,
                "spikes": _spikes_per_decision(ev),
                "pd": ev["baselines"]["pd"]["success_rate"],
                "pd_steps": ev["baselines"]["pd"]["mean_steps_success"],
                "random": ev["baselines"]["random"]["success_rate"],
                "frames_to_final": frames,
                "seconds_to_final": seconds,
                "energy_nj": (energy.get("snn_pj_per_decision") or energy.get("ann_pj_per_decision") or 0) / 1000,
                "train_success": train_ranges_success(run) if train_ranges_success else None,
            }
        )
    return rows


def _spikes_per_decision(ev: dict) -> float | None:
    """Hidden-layer spikes per decision (all layers), None for an ANN."""
    layers = [v for k, v in (ev.get("spikes") or {}).items() if k.startswith("layer") and isinstance(v, dict)]
    return sum(v["spikes_per_decision"] for v in layers) if layers else None


def control_dt(body: str) -> float:
    """Seconds per decision of a body (its default parameters): the point mass's dt, a quadrotor's control step."""
    from uav_snn_rl.envs.bodies import body_of
    from uav_snn_rl.envs.dynamics import TaskParams

    kind = body_of(body)
    return kind.control_dt(TaskParams())


def _pct(values) -> str:
    v = [100 * x for x in values]
    if len(v) == 1:
        return f"{v[0]:.1f}%"
    return f"{statistics.mean(v):.1f}% [{min(v):.1f}, {max(v):.1f}]"


HEAD = (
    "level",
    "PD oracle (layout planner)",
    "ANN",
    "SNN (T=20)",
    "SNN - ANN (points)",
    "SNN frames / s to its final level",
)
RUN_HEAD = (
    "run",
    "held-out success",
    "training-ranges success",
    "ending events (of 1000)",
    "steps (successful)",
    "flight time (s)",
    "spikes / decision",
    "energy / decision",
    "PD steps (s)",
)


def _level_row(lv: str, ann: list[dict], snn: list[dict]) -> str:
    pd = [r["pd"] for r in ann + snn]
    gap = "-"
    if ann and snn:
        diff = statistics.mean(r["success"] for r in snn) - statistics.mean(r["success"] for r in ann)
        gap = f"{100 * diff:+.1f}"
    tf = [(r["frames_to_final"], r["seconds_to_final"]) for r in sorted(snn, key=_order)]
    when = ", ".join("never in a periodic evaluation" if f is None else f"{f / 1000:.0f}k / {s:.0f} s" for f, s in tf)
    when = when or "-"
    cells = [lv, _pct([statistics.mean(pd)]) if pd else "-"]
    cells += [_pct([r["success"] for r in group]) if group else "-" for group in (ann, snn)]
    return markdown_row(cells + [gap, when])


def _run_row(r: dict) -> str:
    events = ", ".join(f"{k} {v}" for k, v in r["events"].items() if v)
    train = f"{100 * r['train_success']:.1f}%" if r["train_success"] is not None else "-"
    steps = f"{r['steps_success']:.1f}" if r["steps_success"] is not None else "-"
    name = f"{r['level']} {r['model'].upper()} seed {r['seed']}"
    dt = control_dt(r["body"])
    seconds = f"{r['steps_success'] * dt:.2f}" if r["steps_success"] is not None else "-"
    spikes = f"{r['spikes']:.0f}" if r["spikes"] is not None else "-"
    pd = f"{r['pd_steps']:.1f} ({r['pd_steps'] * dt:.2f})" if r["pd_steps"] is not None else "-"
    cells = [name, f"{100 * r['success']:.1f}%", train, events, steps, seconds, spikes, f"{r['energy_nj']:.1f} nJ", pd]
    return markdown_row(cells)


def _order(r: dict) -> tuple:
    return (LEVEL_ORDER.index(r["level"]) if r["level"] in LEVEL_ORDER else 99, r["model"] != "snn", r["seed"])


def task_tables(rows: list[dict]) -> str:
    """The per-level table (PD oracle, ANN, SNN, their gap, time to the final level), then one row per run."""
    by = defaultdict(list)
    for r in rows:
        by[(r["level"], r["model"])].append(r)
    levels = [lv for lv in LEVEL_ORDER if any(k[0] == lv for k in by)]
    out = [markdown_row(HEAD), markdown_row(["---"] + ["---:"] * (len(HEAD) - 1))]
    out += [_level_row(lv, by.get((lv, "ann"), []), by.get((lv, "snn"), [])) for lv in levels]
    out += ["", markdown_row(RUN_HEAD), markdown_row(["---", "---:", "---:", "---"] + ["---:"] * (len(RUN_HEAD) - 4))]
    out += [_run_row(r) for r in sorted(rows, key=_order)]
    return "\n".join(out)
