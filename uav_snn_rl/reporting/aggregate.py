"""``uav-snn-aggregate SWEEP_DIR``: a multi-seed sweep, one row per configuration, with 95% intervals over seeds.

Every directory under SWEEP_DIR holding ``episodes.csv`` and ``.hydra/overrides.yaml`` is a run. Runs are grouped
by their overrides without ``seed`` (nor ``resume``, ``logger*``, ``train.progress``, ``train.report`` and
``hydra*``, which do not change what is learned). Per group, over its seeds:

* training success (%) of the last block: episodes 2001-3000 when the run has reached them, else the last 20%
  of its episodes (the table says which);
* evaluation success (%) from ``RUN/eval.json`` when present;
* episodes to 90% rolling success: the first episode e >= 100 where episodes e-99..e succeed >= 90% of the
  time (averaged over the seeds that got there; blank when none did);
* the lowest rolling success (%) after that episode: how far a run falls back once it has flown well; and the
  same over the episodes at the final opening size only (after the curriculum);
* wall time (``summary.json`` ``wall_time_s``);
* spikes per decision (summed over the hidden layers) and estimated energy per decision (SNN pJ, else ANN pJ),
  from ``eval.json``.

Each is the mean with a 95% Student-t interval over seeds (mean +- t_{0.975, n-1} s / sqrt(n)); with one seed,
just the value. Writes ``SWEEP_DIR/aggregate.md``, ``aggregate.csv`` and ``aggregate_curves.png``.
"""

from __future__ import annotations

import csv
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from tqdm import tqdm

from uav_snn_rl.reporting.blocks import BLOCKS, MISSING, block_table
from uav_snn_rl.reporting.report import read_episodes, read_eval, save_figure
from uav_snn_rl.reporting.stats import ROLLING_WINDOW, Z975, rolling_mean
from uav_snn_rl.runfiles import EPISODES_CSV, EVAL_JSON, FINAL_CHECKPOINT, HYDRA_CONFIG, HYDRA_OVERRIDES, SUMMARY_JSON

SUCCESS_THRESHOLD = 0.9  # episodes to reach this rolling training success
LAST_FRACTION = 0.2  # the fallback "last block" of a run that has not reached BLOCKS[-1]
# overrides that do not split groups: a key, or with "*" a prefix (logger, logger.*, hydra.*, hydra/launcher, ...)
EXCLUDED = ("seed", "resume", "logger*", "train.progress", "train.report", "hydra*")
EXCLUDED_KEYS = tuple(e for e in EXCLUDED if not e.endswith("*"))
EXCLUDED_PREFIXES = tuple(e[:-1] for e in EXCLUDED if e.endswith("*"))
EXPECTED_FILES = (EVAL_JSON, FINAL_CHECKPOINT)  # a run without one of them is incomplete (still aggregated)
OUTPUTS = {"md": "aggregate.md", "csv": "aggregate.csv", "png": "aggregate_curves.png"}  # written into SWEEP_DIR

# Two-sided 95% Student-t quantiles t_{0.975, df} for df = 1..30; larger df use a Cornish-Fisher expansion.
_T975 = (
    12.7062,
    4.3027,
    3.1824,
    2.7764,
    2.5706,
    2.4469,
    2.3646,
    2.3060,
    2.2622,
    2.2281,
    2.2010,
    2.1788,
    2.1604,
    2.1448,
    2.1314,
    2.1199,
    2.1098,
    2.1009,
    2.0930,
    2.0860,
    2.0796,
    2.0739,
    2.0687,
    2.0639,
    2.0595,
    2.0555,
    2.0518,
    2.0484,
    2.0452,
    2.0423,
)

# (key, markdown header, format of a value in the markdown table, scale from the stored value to the shown one)
METRICS: tuple[tuple[str, str, str, float], ...] = (
    ("train_success_pct", "Train success, last block (%)", "{:.1f}", 1.0),
    ("eval_success_pct", "Eval success (%)", "{:.1f}", 1.0),
    ("episodes_to_90", "Episodes to 90% rolling success", "{:.0f}", 1.0),
    ("lowest_after_90_pct", "Lowest rolling success after 90% (%)", "{:.0f}", 1.0),
    ("lowest_after_90_final_pct", "Same, at the final opening (%)", "{:.0f}", 1.0),
    ("wall_time_s", "Wall time (min)", "{:.1f}", 1 / 60),
    ("spikes_per_decision", "Spikes / decision", "{:.1f}", 1.0),
    ("energy_pj_per_decision", "Energy / decision (pJ)", "{:.0f}", 1.0),
)


class AggregateError(ValueError):
    """A user error (no such directory, no runs): one line on stderr, exit status 2."""


# ------------------------------------------------------------------------------------------------ statistics


def t_quantile_975(df: int) -> float:
    """t_{0.975, df}, the multiplier of a two-sided 95% Student-t interval."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = Z975
    return (
        z
        + (z**3 + z) / (4 * df)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3)
    )


def mean_ci(values: Sequence[float | None]) -> dict:
    """Mean and 95% Student-t interval of the non-missing values; with one value the interval is the value."""
    xs = [float(v) for v in values if v is not None]
    n = len(xs)
    if n == 0:
        return {"mean": None, "low": None, "high": None, "n": 0}
    mean = sum(xs) / n
    if n == 1:
        return {"mean": mean, "low": mean, "high": mean, "n": 1}
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    half = t_quantile_975(n - 1) * sd / math.sqrt(n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}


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


def episodes_to_threshold(
    rows: Sequence[dict], window: int = ROLLING_WINDOW, threshold: float = SUCCESS_THRESHOLD
) -> int | None:
    """First episode whose trailing full window of ``window`` episodes has success rate >= threshold."""
    if len(rows) < window:
        return None
    rate = rolling_mean([int(r["success"]) for r in rows], window)
    hits = np.nonzero(rate[window - 1 :] >= threshold - 1e-9)[0]
    return int(rows[window - 1 + int(hits[0])]["episode"]) if hits.size else None


def lowest_after_threshold(
    rows: Sequence[dict], window: int = ROLLING_WINDOW, threshold: float = SUCCESS_THRESHOLD
) -> float | None:
    """The lowest rolling training success (%) over full windows from the first one >= threshold to the end
    (None if none reached it): how far a run falls back after it first flew well."""
    if len(rows) < window:
        return None
    rate = rolling_mean([int(r["success"]) for r in rows], window)[window - 1 :]
    hits = np.nonzero(rate >= threshold - 1e-9)[0]
    return 100.0 * float(rate[int(hits[0]) :].min()) if hits.size else None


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
        rows = read_episodes(path / EPISODES_CSV)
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
    run.metrics["wall_time_s"] = _wall_time(path / SUMMARY_JSON)
    ev, run.energy_basis = _eval_part(path / EVAL_JSON)
    run.metrics.update(ev)
    return run


def _read_overrides(path: Path) -> list[str] | None:
    """The run's Hydra overrides, or None (with a warning) when they are unreadable or an evaluation's."""
    try:
        overrides = yaml.safe_load((path / HYDRA_OVERRIDES).read_text(encoding="utf-8")) or []
        if not isinstance(overrides, list):
            raise ValueError("not a list of overrides")
        overrides = [str(o) for o in overrides]
    except (OSError, ValueError, yaml.YAMLError) as exc:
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
    if seed is None and (path / HYDRA_CONFIG).is_file():
        try:
            seed = (yaml.safe_load((path / HYDRA_CONFIG).read_text(encoding="utf-8")) or {}).get("seed")
        except yaml.YAMLError:
            pass
    return seed


def _wall_time(summary_path: Path) -> float | None:
    if not summary_path.is_file():
        return None
    try:
        wall = json.loads(summary_path.read_text(encoding="utf-8")).get("wall_time_s")
        return None if wall is None else float(wall)
    except (ValueError, AttributeError) as exc:
        _warn(f"{summary_path}: ignored ({exc})")
        return None


def _eval_part(eval_path: Path) -> tuple[dict, str]:
    """eval_metrics() of the run's eval.json, all None (with a warning if it is unreadable) without one."""
    if eval_path.is_file():
        try:
            return eval_metrics(read_eval(eval_path))
        except ValueError as exc:
            _warn(f"{eval_path}: ignored ({exc})")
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
        group.stats = {m: mean_ci([r.metrics[m] for r in group.runs]) for m, *_ in METRICS}
        groups.append(group)
    groups.sort(key=lambda g: _natural_key(g.label))
    return groups, shared


# ---------------------------------------------------------------------------------------------- outputs


def _cell(stat: dict, spec: str, scale: float, n_runs: int) -> str:
    if stat["mean"] is None:
        return MISSING
    text = spec.format(stat["mean"] * scale)
    if stat["n"] > 1:
        text += f" [{spec.format(stat['low'] * scale)}, {spec.format(stat['high'] * scale)}]"
    if stat["n"] < n_runs:
        text += f" ({stat['n']}/{n_runs} seeds)"
    return text


def _seeds_text(seeds: Sequence) -> str:
    return ", ".join("?" if s is None else str(s) for s in seeds)


def sweep_name(sweep_dir: Path) -> str:
    """``multirun/ablate_T/DATE`` -> ``ablate_T/DATE`` (the sweep and its date)."""
    resolved = sweep_dir.resolve()
    return f"{resolved.parent.name}/{resolved.name}" if resolved.parent.name else resolved.name


def write_markdown(sweep_dir: Path, groups: Sequence[Group], shared: Sequence[str], path: Path) -> None:
    """``aggregate.md``: what was grouped, one row per group, how each column is computed, one row per run."""
    lines = [
        *_intro_lines(sweep_dir, groups, shared),
        *_group_table(groups),
        "",
        *_column_notes(),
        "",
        f"![Rolling training success per group]({OUTPUTS['png']})\n",
        *_runs_table(sweep_dir, groups),
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _intro_lines(sweep_dir: Path, groups: Sequence[Group], shared: Sequence[str]) -> list[str]:
    n_runs = sum(len(g.runs) for g in groups)
    excluded = ", ".join(f"`{e}`" for e in EXCLUDED[1:])
    return [
        f"# Sweep aggregate: `{sweep_name(sweep_dir)}`\n",
        f"{n_runs} runs in {len(groups)} group(s) under `{sweep_dir}`. Runs are grouped by their Hydra overrides "
        f"without `{EXCLUDED[0]}` (and {excluded})."
        + (f" Shared by every group: `{' '.join(shared)}`." if shared else "")
        + "\n",
        "Each cell: mean over seeds [95% Student-t interval over seeds, mean ± t₀.₉₇₅,ₙ₋₁·s/√n]; a single seed "
        f'shows its value only. "(k/n seeds)": only k of the group\'s n runs have that value. {MISSING} : no '
        "value.\n",
    ]


def _group_table(groups: Sequence[Group]) -> list[str]:
    header = ["Group", "Seeds", *(h for _, h, _, _ in METRICS), "Train block used", "Energy estimate"]
    lines = ["| " + " | ".join(header) + " |", "|---|---|" + "---:|" * len(METRICS) + "---|---|"]
    for g in groups:
        cells = [f"`{g.label}`", f"{len(g.runs)} ({_seeds_text(g.seeds)})"]
        cells += [_cell(g.stats[m], spec, scale, len(g.runs)) for m, _, spec, scale in METRICS]
        cells += [g.basis("train_basis") or MISSING, g.basis("energy_basis") or MISSING]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _column_notes() -> list[str]:
    first, last = BLOCKS[-1]
    return [
        f"* **Train success, last block**: the success rate of training episodes {first}–{last} (the paper's "
        f"convergence block) when a run has reached them, else of the last {LAST_FRACTION:.0%} of its episodes; "
        "the *Train block used* column gives the episodes of each run.",
        f"* **Eval success**: `success_rate` of `RUN/{EVAL_JSON}` (written at the end of training by "
        "`train.final_eval`, or by `uav-snn-eval`), when present.",
        f"* **Episodes to 90% rolling success**: the first episode e ≥ {ROLLING_WINDOW} at which training episodes "
        f"e−{ROLLING_WINDOW - 1}…e succeeded ≥ {SUCCESS_THRESHOLD:.0%} of the time; averaged over the seeds that "
        "reached it (the others have no value).",
        "* **Lowest rolling success after 90%**: from that episode to the run's end, the lowest success rate of a "
        f"full window of {ROLLING_WINDOW} training episodes (the others have no value); **Same, at the final "
        "opening**: the same over the episodes flown at the run's last opening size only (after the curriculum).",
        f"* **Wall time**: `wall_time_s` of `{SUMMARY_JSON}` (training only).",
        f"* **Spikes / decision**: spikes per decision summed over the hidden layers (`{EVAL_JSON}` `spikes`); "
        "**Energy / decision**: the SNN estimate `energy.snn_pj_per_decision` when present, else the ANN "
        "estimate `energy.ann_pj_per_decision` (*Energy estimate* column).",
    ]


def _runs_table(sweep_dir: Path, groups: Sequence[Group]) -> list[str]:
    lines = [
        "## Runs\n",
        "| Group | Seed | Run dir | " + " | ".join(h for _, h, _, _ in METRICS) + " | Train block used |",
        "|---|---:|---|" + "---:|" * len(METRICS) + "---|",
    ]
    for g in groups:
        for r in g.runs:
            cells = [f"`{g.label}`", "?" if r.seed is None else str(r.seed), f"`{r.path.relative_to(sweep_dir)}`"]
            cells += [
                MISSING if r.metrics[m] is None else spec.format(r.metrics[m] * scale) for m, _, spec, scale in METRICS
            ]
            cells.append(r.train_basis)
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_csv(groups: Sequence[Group], path: Path) -> None:
    fields = ["group", "overrides", "n_runs", "seeds"]
    for m, *_ in METRICS:
        fields += [f"{m}_mean", f"{m}_ci95_low", f"{m}_ci95_high", f"{m}_n"]
    fields += ["train_block", "energy_estimate"]
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for g in groups:
            row = {
                "group": g.label,
                "overrides": " ".join(g.key),
                "n_runs": len(g.runs),
                "seeds": " ".join("" if s is None else str(s) for s in g.seeds),
                "train_block": g.basis("train_basis"),
                "energy_estimate": g.basis("energy_basis"),
            }
            for m, *_ in METRICS:
                s = g.stats[m]
                row.update(
                    {f"{m}_mean": s["mean"], f"{m}_ci95_low": s["low"], f"{m}_ci95_high": s["high"], f"{m}_n": s["n"]}
                )
            writer.writerow({k: ("" if v is None else v) for k, v in row.items()})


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


def plot_curves(groups: Sequence[Group], path: Path, title: str) -> None:
    fig = Figure(figsize=(9.5, 5.6), layout="constrained")
    ax = fig.add_subplot()
    colors = [f"C{i % 10}" for i in range(len(groups))]
    longest = 0
    for g, color in zip(groups, colors):
        episodes, mean, lo, hi = group_curve(g)
        if episodes.size == 0:
            continue
        longest = max(longest, int(episodes[-1]))
        ax.fill_between(episodes, lo, hi, color=color, alpha=0.18, linewidth=0)
        n = len(g.runs)
        ax.plot(
            episodes,
            mean,
            color=color,
            linewidth=1.8,
            marker="o" if episodes.size < 30 else None,
            markersize=3,
            label=f"{g.label} ({n} seed{'s' if n != 1 else ''})",
        )
    ax.axhline(
        100 * SUCCESS_THRESHOLD,
        color="0.4",
        linestyle="--",
        linewidth=1,
        label=f"{SUCCESS_THRESHOLD:.0%} (episodes-to-90% threshold)",
    )
    for first, _ in BLOCKS[1:]:
        if first <= longest:
            ax.axvline(first - 0.5, color="0.8", linestyle=":", linewidth=0.9, zorder=0)
    ax.set_ylim(-2, 102)
    ax.set_xlim(left=0)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(
        "training episode" + (" (dotted lines: the paper's training blocks)" if longest > BLOCKS[0][1] else "")
    )
    ax.set_ylabel(f"training success rate (%), rolling mean of {ROLLING_WINDOW} episodes")
    ax.set_title(
        f"{title}\nline: mean over seeds; band: min–max over seeds "
        f"(the first {ROLLING_WINDOW - 1} episodes average the episodes so far)",
        fontsize=10,
    )
    ax.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=min(4, len(groups) + 1), fontsize=8)
    save_figure(fig, path)


def aggregate(sweep_dir: str | Path, progress: bool | None = None, notify=None) -> dict[str, Path]:
    """Write the three aggregate files into ``sweep_dir``; return their paths. ``progress``: show a progress bar
    while reading the runs (None: when stderr is a terminal); ``notify(line)``: told of each incomplete run."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise AggregateError(f"sweep directory {str(sweep_dir)!r} does not exist")
    runs = find_runs(sweep_dir, progress, notify)
    if not runs:
        raise AggregateError(
            f"no runs under {str(sweep_dir)!r} (a run is a directory holding {EPISODES_CSV} and {HYDRA_OVERRIDES})"
        )
    groups, shared = group_runs(runs)
    out = {kind: sweep_dir / name for kind, name in OUTPUTS.items()}
    write_markdown(sweep_dir, groups, shared, out["md"])
    write_csv(groups, out["csv"])
    plot_curves(groups, out["png"], f"Rolling training success per configuration: {sweep_name(sweep_dir)}")
    return out
