"""The reports' tables in markdown (and the sweep's CSV): a run's training and evaluation beside the reference
log and the paper, a sweep's groups and runs, and success at frame budgets.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from uav_snn_rl.reporting.blocks import (
    BLOCKS,
    METRICS,
    MISSING,
    OUTSIDE_MARK,
    PAPER_SUMMARY,
    PAPER_TABLE2,
    outside_paper_range,
)
from uav_snn_rl.reporting.efficiency import BUDGETS, MARKS, CurveGroup
from uav_snn_rl.reporting.runs import EXCLUDED, LAST_FRACTION, SWEEP_METRICS, Group
from uav_snn_rl.reporting.stats import INTERVAL_METHOD, ROLLING_WINDOW, SUCCESS_THRESHOLD, wilson_interval
from uav_snn_rl.runfiles import EVAL_JSON, SUMMARY_JSON


def markdown_row(cells: Sequence) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _fmt(value: float | int | None, spec: str = "{:.2f}") -> str:
    return MISSING if value is None else spec.format(value)


# ----------------------------------------------------------------------------------------------- a run


# (row label, summary() key, format, scale to the shown value) of the overall training figures
SUMMARY_ROWS = (
    ("Episodes", "episodes", "{:d}", 1),
    ("Full successes", "successes", "{:d}", 1),
    ("Success rate (%)", "success_rate", "{:.2f}", 100),
    ("Avg. reward", "mean_reward", "{:.2f}", 1),
    ("Avg. episode length (steps)", "mean_steps", "{:.2f}", 1),
    ("Avg. windows passed", "mean_windows_passed", "{:.2f}", 1),
)


def summaries_markdown(sources: Mapping[str, Mapping]) -> str:
    """The overall training figures (``blocks.summary()``) of each source, one column each."""
    lines = ["| Metric | " + " | ".join(sources) + " |", "|---|" + "---:|" * len(sources)]
    for label, key, spec, scale in SUMMARY_ROWS:
        cells = [_fmt(None if s[key] is None else s[key] * scale, spec) for s in sources.values()]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_markdown(ours: Mapping, ref: Mapping) -> str:
    """Section 4.2's overall figures: this run, the reference log, and the paper's claim."""
    return summaries_markdown({"this run": ours, "reference log": ref, "paper (§4.2)": PAPER_SUMMARY})


def _count_outside(table: list[dict]) -> tuple[int, int]:
    """(cells outside the paper's range, cells with a value) of a block table over BLOCKS."""
    outside = total = 0
    for key, _, digits, _ in METRICS:
        for i, block in enumerate(table):
            if block[key] is not None:
                total += 1
                outside += outside_paper_range(block[key], *PAPER_TABLE2[key][i], digits)
    return outside, total


def table2_implied_success_rate() -> float:
    """The overall training success rate that Table 2's midpoints imply, weighting each block by its length."""
    weights = [last - first + 1 for first, last in BLOCKS]
    mids = [(lo + hi) / 2 for lo, hi in PAPER_TABLE2["success_pct"]]
    return sum(w * m for w, m in zip(weights, mids)) / sum(weights) / 100.0


def _success_cell(result: Mapping) -> str:
    rate = result.get("success_rate")
    if rate is None:
        return "–"
    ci = result.get("success_ci95")
    n = result.get("episodes")
    if ci is None and n:
        ci = wilson_interval(round(rate * n), n)
    text = f"{100 * rate:.1f}"
    return text if ci is None else f"{text} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def evaluation_markdown(result: Mapping) -> str:
    """The evaluated policy beside any baselines, then its spike and energy figures when present."""
    out = [_policies_table(result)]
    if result.get("spikes"):
        out.append(_spikes_markdown(result["spikes"]))
    if result.get("energy"):
        out.append(_energy_markdown(result["energy"]))
    return "\n".join(out)


def _policies_table(result: Mapping) -> str:
    """One column per policy (the evaluated one, then its baselines): success, reward, lengths, ending events."""
    policies = {str(result.get("policy", "evaluated policy")): result, **result.get("baselines", {})}
    names = list(policies)
    lines = ["| Metric | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]

    def row(label: str, cells: Sequence[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    def cells(key: str, spec: str = "{:.2f}") -> list[str]:
        return [_fmt(p.get(key), spec) for p in policies.values()]

    row("Episodes", cells("episodes", "{}"))
    row("Success rate (%) [Wilson 95% CI]", [_success_cell(p) for p in policies.values()])
    row("Avg. reward", cells("mean_reward"))
    row("Avg. windows passed", cells("mean_windows_passed"))
    row("Avg. episode length, all (steps)", cells("mean_steps"))
    row("Avg. episode length, successful (steps)", cells("mean_steps_success"))
    if any("time_optimal_steps" in p for p in policies.values()):
        row("Time-optimal length (steps)", cells("time_optimal_steps", "{}"))
    if any("deterministic" in p for p in policies.values()):
        row(
            "Deterministic actions",
            [{True: "yes", False: "no"}.get(p.get("deterministic"), MISSING) for p in policies.values()],
        )
    for event in sorted({e for p in policies.values() for e in p.get("events", {})}):
        row(f"Ending event: {event}", [str(p.get("events", {}).get(event, 0)) for p in policies.values()])
    return "\n".join(lines) + "\n"


SPIKE_COLUMNS = (
    ("spikes_per_decision", "spikes / decision"),
    ("spikes_per_episode", "spikes / episode"),
    ("firing_rate_per_step", "firing rate (per neuron per step)"),
    ("firing_rate_hz", "firing rate (Hz)"),
    ("temporal_sparsity", "temporal sparsity"),
    ("silent_fraction", "silent fraction"),
)


def _spikes_markdown(spikes: Mapping) -> str:
    """One row per layer of the evaluation's spike statistics."""
    lines = ["| Layer | " + " | ".join(h for _, h in SPIKE_COLUMNS) + " |", "|---|" + "---:|" * len(SPIKE_COLUMNS)]
    for layer, s in spikes.items():
        if not isinstance(s, Mapping):  # "time_base", "decisions"
            continue
        cells = [_fmt(s.get(k), "{:.4g}") for k, _ in SPIKE_COLUMNS]
        lines.append(f"| {layer} | " + " | ".join(cells) + " |")
    base = spikes.get("time_base", "")
    return (
        f"Spiking activity of the evaluated policy ({base}; temporal sparsity = share of SNN steps "
        "with no spike in the layer; silent = neurons that never fired):\n\n" + "\n".join(lines) + "\n"
    )


def _energy_markdown(energy: Mapping) -> str:
    snn, ann = energy.get("snn_pj_per_decision"), energy.get("ann_pj_per_decision")
    lines = [
        "| Estimate | value |",
        "|---|---:|",
        f"| SNN energy per decision (pJ) | {_fmt(snn, '{:,.1f}')} |",
        f"| ANN energy per decision, same layers (pJ) | {_fmt(ann, '{:,.1f}')} |",
    ]
    if snn and ann:
        lines.append(f"| ANN / SNN | {ann / snn:.2f} |")
    text = "Energy estimate:\n\n" + "\n".join(lines) + "\n"
    if energy.get("formula"):
        text += f"\nFormula: `{energy['formula']}`\n"
    return text


def outside_note(ours_blocks: list[dict], ref_blocks: list[dict]) -> str:
    ours_out, ours_cells = _count_outside(ours_blocks)
    ref_out, ref_cells = _count_outside(ref_blocks)
    return (
        f"{OUTSIDE_MARK} outside the paper's claimed range. This run: {ours_out} of {ours_cells} block values "
        f'outside; reference log: {ref_out} of {ref_cells}. "Episodes present" counts the episodes of each '
        "block that the run has reached. Table 2's success midpoints imply an overall training success rate of "
        f"{100 * table2_implied_success_rate():.1f}%, against the {100 * PAPER_SUMMARY['success_rate']:.2f}% "
        "reported in section 4.2 (and found in the reference log).\n"
    )


# --------------------------------------------------------------------------------------------- a sweep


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


def write_aggregate_markdown(
    sweep_dir: Path, groups: Sequence[Group], shared: Sequence[str], path: Path, figure: str
) -> None:
    """``aggregate.md``: what was grouped, one row per group, how each column is computed, the curves
    (``figure``, beside it), one row per run."""
    lines = [
        *_intro_lines(sweep_dir, groups, shared),
        *_group_table(groups),
        "",
        *_column_notes(),
        "",
        f"![Rolling training success per group]({figure})\n",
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
        f"Each cell: mean over seeds [{INTERVAL_METHOD}]; a single seed "
        f'shows its value only. "(k/n seeds)": only k of the group\'s n runs have that value. {MISSING} : no '
        "value.\n",
    ]


def _group_table(groups: Sequence[Group]) -> list[str]:
    header = ["Group", "Seeds", *(h for _, h, _, _ in SWEEP_METRICS), "Train block used", "Energy estimate"]
    lines = ["| " + " | ".join(header) + " |", "|---|---|" + "---:|" * len(SWEEP_METRICS) + "---|---|"]
    for g in groups:
        cells = [f"`{g.label}`", f"{len(g.runs)} ({_seeds_text(g.seeds)})"]
        cells += [_cell(g.stats[m], spec, scale, len(g.runs)) for m, _, spec, scale in SWEEP_METRICS]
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
        "| Group | Seed | Run dir | " + " | ".join(h for _, h, _, _ in SWEEP_METRICS) + " | Train block used |",
        "|---|---:|---|" + "---:|" * len(SWEEP_METRICS) + "---|",
    ]
    for g in groups:
        for r in g.runs:
            cells = [f"`{g.label}`", "?" if r.seed is None else str(r.seed), f"`{r.path.relative_to(sweep_dir)}`"]
            cells += [
                MISSING if r.metrics[m] is None else spec.format(r.metrics[m] * scale)
                for m, _, spec, scale in SWEEP_METRICS
            ]
            cells.append(r.train_basis)
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_aggregate_csv(groups: Sequence[Group], path: Path) -> None:
    fields = ["group", "overrides", "n_runs", "seeds"]
    for m, *_ in SWEEP_METRICS:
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
            for m, *_ in SWEEP_METRICS:
                s = g.stats[m]
                row.update(
                    {f"{m}_mean": s["mean"], f"{m}_ci95_low": s["low"], f"{m}_ci95_high": s["high"], f"{m}_n": s["n"]}
                )
            writer.writerow({k: ("" if v is None else v) for k, v in row.items()})


# ---------------------------------------------------------------------------------------- frame budgets


def efficiency_rows(groups: Sequence[CurveGroup], budgets: Sequence[int] = BUDGETS) -> list[list[str]]:
    """Markdown cells per group: seeds, success at each frame budget (mean, min-max over seeds; '-' past the
    shortest run), and the frames at which each seed first reached each of :data:`MARKS`."""
    rows = []
    for g in groups:
        cells = [g.label, str(len(g.curves))]
        for b in budgets:
            v = 100.0 * np.array([c.at(np.array([float(b)]))[0] for c in g.curves])
            if np.isnan(v).any():
                cells.append("-")
            else:
                cells.append(f"{v.mean():.1f}" + (f" ({v.min():.0f}-{v.max():.0f})" if len(v) > 1 else ""))
        for mark in MARKS:
            hits = [c.first_frames(mark) for c in g.curves]
            cells.append(", ".join("-" if h is None else f"{h / 1000:.0f}k" for h in hits))
        rows.append(cells)
    return rows


def efficiency_markdown(groups: Sequence[CurveGroup], budgets: Sequence[int] = BUDGETS) -> str:
    """The groups' success at each frame budget and the frames of their first 90% and 95%, one row each."""
    header = ["", "seeds", *(f"{b // 1000}k frames" for b in budgets), *(f"first {m:.0%} (per seed)" for m in MARKS)]
    lines = ["| " + " | ".join(header) + " |", "|---|---:|" + "---:|" * len(budgets) + "---|" * len(MARKS)]
    lines += ["| " + " | ".join(cells) + " |" for cells in efficiency_rows(groups, budgets)]
    return "\n".join(lines) + "\n"


def write_efficiency_table(groups: Sequence[CurveGroup], path: str | Path, budgets: Sequence[int] = BUDGETS) -> None:
    Path(path).write_text(efficiency_markdown(groups, budgets), encoding="utf-8")
