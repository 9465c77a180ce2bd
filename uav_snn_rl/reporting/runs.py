"""The runs of a sweep and their groups: what each run's files say, and runs grouped by configuration.

Every directory under a sweep holding ``episodes.csv`` and ``.hydra/overrides.yaml`` is a run. Runs are grouped
by their overrides without ``seed`` (nor ``resume``, ``logger*``, ``train.progress``, ``train.report`` and
``hydra*``, which do not change what is learned); a group's statistics are over its seeds.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from uav_snn_rl.reporting.blocks import BLOCKS, MISSING, block_table
from uav_snn_rl.reporting.stats import (
    ROLLING_WINDOW,
    episodes_to_threshold,
    lowest_after_threshold,
    mean_ci,
    rolling_mean,
)
from uav_snn_rl.runfiles import (
    EPISODES_CSV,
    EVAL_JSON,
    FINAL_CHECKPOINT,
    HYDRA_OVERRIDES,
    SUMMARY_JSON,
    read_config_value,
    read_episodes,
    read_eval,
    read_overrides,
    read_summary,
)

LAST_FRACTION = 0.2  # the fallback "last block" of a run that has not reached BLOCKS[-1]

# overrides that do not split groups: a key, or with "*" a prefix (logger, logger.*, hydra.*, hydra/launcher, ...)
EXCLUDED = ("seed", "resume", "logger*", "train.progress", "train.report", "hydra*")
EXCLUDED_KEYS = tuple(e for e in EXCLUDED if not e.endswith("*"))
EXCLUDED_PREFIXES = tuple(e[:-1] for e in EXCLUDED if e.endswith("*"))
EXPECTED_FILES = (EVAL_JSON, FINAL_CHECKPOINT)  # a run without one of them is incomplete (still aggregated)

# (key, markdown header, format of a value in the markdown table, scale from the stored value to the shown one)
SWEEP_METRICS: tuple[tuple[str, str, str, float], ...] = (
    ("train_success_pct", "Train success, last block (%)", "{:.1f}", 1.0),
    ("eval_success_pct", "Eval success (%)", "{:.1f}", 1.0),
    ("episodes_to_90", "Episodes to 90% rolling success", "{:.0f}", 1.0),
    ("lowest_after_90_pct", "Lowest rolling success after 90% (%)", "{:.0f}", 1.0),
    ("lowest_after_90_final_pct", "Same, at the final opening (%)", "{:.0f}", 1.0),
    ("wall_time_s", "Wall time (min)", "{:.1f}", 1 / 60),
    ("spikes_per_decision", "Spikes / decision", "{:.1f}", 1.0),
    ("energy_pj_per_decision", "Energy / decision (pJ)", "{:.0f}", 1.0),
)


# ------------------------------------------------------------------------------------------------- one run


@dataclass
class Run:
    path: Path
    overrides: list[str]  # all task overrides of the run
    key: tuple[str, ...]  # the grouping overrides (no seed, logger, ...), sorted
    seed: int | None
    rows: list[dict]
    metrics: dict = field(default_factory=dict)
    train_basis: str = ""
    energy_basis: str = ""
    missing: tuple[str, ...] = ()  # the EXPECTED_FILES the run does not have


def override_key(override: str) -> str:
    """``+model.beta=0.8`` -> ``model.beta``; ``~foo`` -> ``foo``."""
    name = override.split("=", 1)[0].lstrip("~+")
    return name.split("@", 1)[0]


def is_grouping_override(override: str) -> bool:
    key = override_key(override)
    if key in EXCLUDED_KEYS:
        return False
    return not any(key == p or key.startswith(p + ".") or key.startswith(p + "/") for p in EXCLUDED_PREFIXES)


def last_block_success(rows: Sequence[dict]) -> tuple[float | None, str]:
    """Training success (%) of BLOCKS[-1] when the run reached it, else of its last 20% of episodes."""
    if not rows:
        return None, "no episodes"
    first, last = BLOCKS[-1]
    block = block_table(rows, [(first, last)])[0]
    if block["n"]:
        reached = max(int(r["episode"]) for r in rows if first <= int(r["episode"]) <= last)
        return block["success_pct"], f"episodes {first}–{reached}"
    k = max(1, math.ceil(LAST_FRACTION * len(rows)))
    tail = rows[-k:]
    return (
        100.0 * sum(int(r["success"]) for r in tail) / k,
        f"last {LAST_FRACTION:.0%}: episodes {tail[0]['episode']}–{tail[-1]['episode']}",
    )


def at_final_opening(rows: Sequence[dict]) -> list[dict]:
    """The episodes flown at the run's last opening size: after the curriculum, the task proper."""
    if not rows:
        return []
    final = float(rows[-1]["window_size"])
    return [r for r in rows if abs(float(r["window_size"]) - final) < 1e-9]


def eval_metrics(result: dict) -> tuple[dict, str]:
    """(success %, spikes per decision summed over layers, energy per decision) from an eval.json, and
    which energy estimate was used."""
    out = {"eval_success_pct": None, "spikes_per_decision": None, "energy_pj_per_decision": None}
    if result.get("success_rate") is not None:
        out["eval_success_pct"] = 100.0 * float(result["success_rate"])
    spikes = result.get("spikes") or {}
    layers = [
        s["spikes_per_decision"]
        for name, s in spikes.items()
        if isinstance(s, dict) and s.get("spikes_per_decision") is not None
    ]
    if layers:
        out["spikes_per_decision"] = float(sum(layers))
    energy = result.get("energy") or {}
    basis = ""
    for key, name in (("snn_pj_per_decision", "SNN"), ("ann_pj_per_decision", "ANN")):
        if energy.get(key) is not None:
            out["energy_pj_per_decision"], basis = float(energy[key]), name
            break
    return out, basis


def _warn(message: str) -> None:
    tqdm.write(f"warning: {message}", file=sys.stderr)  # above a progress bar, if one is shown


def load_run(path: Path) -> Run | None:
    """One run directory, or None (with a warning) when it cannot be read."""
    overrides = _read_overrides(path)
    if overrides is None:
        return None
    try:
        rows = read_episodes(path)
    except (OSError, ValueError) as exc:  # e.g. a job still writing its first row
        _warn(f"skipping {path}: {exc}")
        return None
    key = tuple(sorted(o for o in overrides if is_grouping_override(o)))
    run = Run(
        path=path,
        overrides=overrides,
        key=key,
        seed=_run_seed(path, overrides),
        rows=rows,
        missing=tuple(name for name in EXPECTED_FILES if not (path / name).is_file()),
    )
    run.metrics["train_success_pct"], run.train_basis = last_block_success(rows)
    run.metrics["episodes_to_90"] = episodes_to_threshold(rows)
    run.metrics["lowest_after_90_pct"] = lowest_after_threshold(rows)
    run.metrics["lowest_after_90_final_pct"] = lowest_after_threshold(at_final_opening(rows))
    run.metrics["wall_time_s"] = _wall_time(path)
    ev, run.energy_basis = _eval_part(path)
    run.metrics.update(ev)
    return run


def _read_overrides(path: Path) -> list[str] | None:
    """The run's Hydra overrides, or None (with a warning) when they are unreadable or an evaluation's."""
    try:
        overrides = read_overrides(path)
    except (OSError, ValueError) as exc:
        _warn(f"skipping {path}: unreadable {HYDRA_OVERRIDES} ({exc})")
        return None
    if any(override_key(o) in ("checkpoint", "policy") for o in overrides):
        _warn(
            f"skipping {path}: {HYDRA_OVERRIDES} is an evaluation's ({', '.join(overrides)}); evaluate into a "
            "run dir with hydra.output_subdir=.eval_hydra so the training's .hydra stays"
        )
        return None
    return overrides


def _run_seed(path: Path, overrides: Sequence[str]) -> int | None:
    """The ``seed=`` override, else the seed of the run's Hydra config, else None."""
    seed = None
    for o in overrides:
        if override_key(o) == "seed":
            seed = int(o.split("=", 1)[1])
    return read_config_value(path, "seed") if seed is None else seed


def _wall_time(path: Path) -> float | None:
    if not (path / SUMMARY_JSON).is_file():
        return None
    try:
        wall = read_summary(path).get("wall_time_s")
        return None if wall is None else float(wall)
    except (TypeError, ValueError) as exc:
        _warn(f"ignored: {exc}")
        return None


def _eval_part(path: Path) -> tuple[dict, str]:
    """eval_metrics() of the run's eval.json, all None (with a warning if it is unreadable) without one."""
    if (path / EVAL_JSON).is_file():
        try:
            return eval_metrics(read_eval(path))
        except ValueError as exc:
            _warn(f"ignored: {exc}")
    return {"eval_success_pct": None, "spikes_per_decision": None, "energy_pj_per_decision": None}, ""


def find_runs(sweep_dir: Path, progress: bool | None = None, notify=None) -> list[Run]:
    """Every readable run under ``sweep_dir``, with a progress bar on stderr (``progress=None``: when stderr is a
    terminal); then ``notify(line)`` once per incomplete run, if given."""
    paths = [p.parent for p in sorted(sweep_dir.rglob(EPISODES_CSV)) if (p.parent / HYDRA_OVERRIDES).is_file()]
    runs = []
    with tqdm(
        paths,
        desc="reading runs",
        unit="run",
        file=sys.stderr,
        dynamic_ncols=True,
        disable=None if progress is None else not progress,
    ) as bar:
        for path in bar:
            run = load_run(path)
            if run is not None:
                runs.append(run)
                bar.set_postfix_str(_success_so_far(runs), refresh=False)
    for run in runs:
        if run.missing and notify is not None:
            notify(f"incomplete run {run.path}: " + ", ".join(f"no {name}" for name in run.missing))
    return runs


def _success_so_far(runs: Sequence[Run]) -> str:
    """The mean training (last block) and evaluation success of the runs read so far, for the progress bar."""
    text = []
    for metric, name in (("train_success_pct", "train"), ("eval_success_pct", "eval")):
        values = [r.metrics[metric] for r in runs if r.metrics[metric] is not None]
        if values:
            text.append(f"{name} {sum(values) / len(values):.1f}%")
    return "success so far: " + (", ".join(text) if text else MISSING)


# ----------------------------------------------------------------------------------------------- groups


def _natural_key(text: str):
    """Sort ``model.num_steps=5`` before ``=10`` and ``beta=0.8`` before ``0.95``."""
    return [
        (0, float(part), "") if re.fullmatch(r"\d+(\.\d+)?", part) else (1, 0.0, part)
        for part in re.split(r"(\d+(?:\.\d+)?)", text)
        if part
    ]


@dataclass
class Group:
    key: tuple[str, ...]
    label: str
    runs: list[Run]
    stats: dict = field(default_factory=dict)

    @property
    def seeds(self) -> list:
        return sorted((r.seed for r in self.runs), key=lambda s: (s is None, s))

    def basis(self, attr: str) -> str:
        values = sorted({getattr(r, attr) for r in self.runs if getattr(r, attr)}, key=_natural_key)
        return "; ".join(values)


def group_runs(runs: Sequence[Run]) -> tuple[list[Group], list[str]]:
    """Groups in natural order of their labels, and the grouping overrides every group shares."""
    by_key: dict[tuple[str, ...], list[Run]] = {}
    for run in runs:
        by_key.setdefault(run.key, []).append(run)
    shared = sorted(set.intersection(*(set(k) for k in by_key)), key=_natural_key)
    groups = []
    for key, members in by_key.items():
        varying = [o for o in key if o not in shared]
        if len(by_key) == 1:
            label = "all runs"
        else:
            label = ", ".join(varying) if varying else "(shared overrides only)"
        group = Group(key=key, label=label, runs=sorted(members, key=lambda r: (r.seed is None, r.seed, str(r.path))))
        group.stats = {m: mean_ci([r.metrics[m] for r in group.runs]) for m, *_ in SWEEP_METRICS}
        groups.append(group)
    groups.sort(key=lambda g: _natural_key(g.label))
    return groups, shared


def group_curve(group: Group, window: int = ROLLING_WINDOW) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(episodes, mean, min, max) over seeds of the rolling training success (%), episode by episode."""
    length = max((int(r.rows[-1]["episode"]) for r in group.runs if r.rows), default=0)
    curves = np.full((len(group.runs), length), np.nan)
    for i, run in enumerate(group.runs):
        if run.rows:
            episodes = np.array([int(r["episode"]) for r in run.rows]) - 1
            curves[i, episodes] = 100.0 * rolling_mean([int(r["success"]) for r in run.rows], window)
    present = ~np.isnan(curves).all(axis=0)
    episodes = np.arange(1, length + 1)[present]
    curves = curves[:, present]
    return episodes, np.nanmean(curves, axis=0), np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)
