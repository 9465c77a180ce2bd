"""The run report: ``RUN_DIR/report.md`` and ``RUN_DIR/figures/*.png``, fitted to how the run collected.

A one-episode protocol (``collector=episode``, the paper's) is set beside the reference run and the paper:
section 4.2's figures and Table 2's blocks. A batched preset (``collector=vector``) learns from many short
updates, so episodes 1-3000 say little of it: its report sets success against frames and updates (the eval
history) and beside the reference log in frames of experience.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from pathlib import Path

from uav_snn_rl.reporting.blocks import block_table, format_block_markdown, summary
from uav_snn_rl.reporting.efficiency import CurveGroup, history_curve, training_curve
from uav_snn_rl.reporting.figures import (
    BLOCK_FIGURES,
    plot_block_metric,
    plot_efficiency,
    plot_eval_history,
    plot_learning_curves,
    plot_trajectories,
    plot_window_size,
)
from uav_snn_rl.reporting.reference import REFERENCE_LABEL, load_reference
from uav_snn_rl.reporting.stats import ROLLING_WINDOW
from uav_snn_rl.reporting.tables import (
    efficiency_markdown,
    evaluation_markdown,
    markdown_row,
    outside_note,
    summaries_markdown,
    summary_markdown,
)
from uav_snn_rl.reporting.targets import TARGET_MARKS, first_hits
from uav_snn_rl.runfiles import (
    EPISODES_CSV,
    EVAL_HISTORY_CSV,
    EVAL_JSON,
    FIGURES_DIR,
    FLIGHTS_GIF,
    REPORT_MD,
    SUMMARY_JSON,
    read_episodes,
    read_eval,
    read_eval_history,
    read_summary,
    run_collector_kind,
    run_env_spec,
)


def write_report(run_dir: str | Path, collector: str | None = None) -> Path:
    """Write ``report.md`` and its figures for a run directory holding ``episodes.csv`` (and maybe ``eval.json``,
    ``eval_history.csv``, ``flights.gif``); ``collector`` (``episode`` or ``vector``) is how the run collected,
    by default what its ``.hydra/config.yaml`` says."""
    run_dir = Path(run_dir)
    ours = read_episodes(run_dir)
    result = read_eval(run_dir) if (run_dir / EVAL_JSON).is_file() else None
    fig_dir = run_dir / FIGURES_DIR
    fig_dir.mkdir(exist_ok=True)
    if (collector or run_collector_kind(run_dir)) == "vector":
        md = _batched_markdown(run_dir, ours, result, fig_dir)
    else:
        md = _episode_protocol_markdown(run_dir, ours, result, fig_dir)
    if result is not None:
        md += _evaluation_section(run_dir, result, fig_dir)
    if (run_dir / FLIGHTS_GIF).is_file():
        md += ["## Evaluation flights\n", f"![Evaluation flights]({FLIGHTS_GIF})\n"]
    report = run_dir / REPORT_MD
    report.write_text("\n".join(md), encoding="utf-8")
    return report


def _episode_protocol_markdown(run_dir: Path, ours: list[dict], result: Mapping | None, fig_dir: Path) -> list[str]:
    """This run beside the reference log and the paper: section 4.2, Table 2's blocks, curves, curriculum."""
    ref = load_reference()
    ours_blocks, ref_blocks = block_table(ours), block_table(ref)
    _training_figures(ours, ref, ours_blocks, ref_blocks, fig_dir)
    return _intro_markdown(run_dir, ours, result) + _training_markdown(ours, ref, ours_blocks, ref_blocks)


def _training_figures(
    ours: list[dict], ref: list[dict], ours_blocks: list[dict], ref_blocks: list[dict], fig_dir: Path
) -> None:
    for key, name, title, ylabel in BLOCK_FIGURES:
        plot_block_metric(key, title, ylabel, ours_blocks, ref_blocks, fig_dir / name)
    plot_learning_curves(ours, ref, fig_dir / "learning_curves.png")
    plot_window_size(ours, ref, fig_dir / "window_size.png")


def _intro_markdown(run_dir: Path, ours: list[dict], result: Mapping | None) -> list[str]:
    return [
        f"# Training report: `{run_dir.name}`\n",
        f"{len(ours)} training episodes from `{EPISODES_CSV}`"
        + (f", last window size {ours[-1]['window_size']:g}" if ours else "")
        + (f"; evaluation from `{EVAL_JSON}`." if result is not None else f"; no `{EVAL_JSON}`.")
        + "\n",
        "The reference log is the reference implementation's 3000-episode training run (seed 7); the paper's "
        "figures are those of section 4.2 and Table 2.\n",
    ]


def _training_markdown(ours: list[dict], ref: list[dict], ours_blocks: list[dict], ref_blocks: list[dict]) -> list[str]:
    """Section 4.2's overall figures, Table 2's blocks with their figures, the learning curves, the curriculum."""
    md = ["## Overall training performance (section 4.2)\n", summary_markdown(summary(ours), summary(ref))]
    if ours:
        md.append(_events_line(ours))
    md += [
        "## Performance by training block (Table 2)\n",
        format_block_markdown({"this run": ours_blocks, "reference log": ref_blocks}),
        outside_note(ours_blocks, ref_blocks),
    ]
    md += [f"![{title}](figures/{name})\n" for _, name, title, _ in BLOCK_FIGURES]
    md += [
        "## Learning curves\n",
        "![Learning curves](figures/learning_curves.png)\n",
        "## Curriculum\n",
        "![Window size over training](figures/window_size.png)\n",
    ]
    return md


def _evaluation_section(run_dir: Path, result: Mapping, fig_dir: Path) -> list[str]:
    """The evaluation tables, and the trajectories drawn in the run's own task geometry when eval.json has them."""
    md = ["## Evaluation\n", evaluation_markdown(result)]
    if result.get("trajectories") and result.get("window_size") is not None:
        params = run_env_spec(run_dir, result).params
        plot_trajectories(result["trajectories"], params, result["window_size"], fig_dir / "trajectories_3d.png")
        md.append("![Evaluation trajectories](figures/trajectories_3d.png)\n")
    return md


# ------------------------------------------------------------------------------------------ batched presets


def _batched_markdown(run_dir: Path, ours: list[dict], result: Mapping | None, fig_dir: Path) -> list[str]:
    """A batched run: success against updates and frames, beside the reference log in frames, then its episodes."""
    history = read_eval_history(run_dir) if (run_dir / EVAL_HISTORY_CSV).is_file() else []
    run = read_summary(run_dir) if (run_dir / SUMMARY_JSON).is_file() else {}
    frames = run.get("frames", history[-1]["frames"] if history else None)
    updates = run.get("updates", history[-1]["updates"] if history else None)
    counted = ""
    if frames is not None:
        counted = f", {frames:,} frames"
        im = run.get("imitation")  # what ran, as the summary counted it: imitation rounds, then PPO updates
        if im and updates is not None:
            counted += f": {im['rounds']} imitation rounds ({im['frames']:,} frames), then {updates} PPO updates"
        elif updates is not None:
            counted += f" in {updates} PPO updates"
    md = [
        f"# Training report: `{run_dir.name}`\n",
        f"{len(ours)} training episodes from `{EPISODES_CSV}`{counted}"
        + (f"; evaluation from `{EVAL_JSON}`." if result is not None else f"; no `{EVAL_JSON}`.")
        + "\n",
        "A batched preset (`collector=vector`): each update learns from a batch of many environments' steps, not "
        "from one episode, so its progress is read against updates and frames of experience, and beside the "
        "reference implementation's run (3000 episodes, seed 7) in frames. The paper's Table 2 blocks (episodes "
        "1-3000) describe the one-episode protocol (`collector=episode`), whose reports show them.\n",
    ]
    md += _eval_history_section(history, fig_dir)
    md += _data_efficiency_section(ours, history, fig_dir)
    plot_learning_curves(ours, None, fig_dir / "learning_curves.png")
    md += ["## Training episodes\n", summaries_markdown({"this run": summary(ours)}), _events_line(ours)]
    md += ["![Learning curves](figures/learning_curves.png)\n"]
    return md


def _eval_history_section(history: list[dict], fig_dir: Path) -> list[str]:
    md = ["## Success against updates and frames\n"]
    if not history:
        return md + [f"No `{EVAL_HISTORY_CSV}`: train with `train.eval_every=N` (> 0) to evaluate periodically.\n"]
    hits = first_hits(history)
    lines = ["| | update | frames | training time (s) | deterministic success (%) |", "|---|---:|---:|---:|---:|"]
    named = [(f"first at or above {m:.0%}", hits[m]) for m in TARGET_MARKS] + [("last", hits["last"])]
    for name, r in named:
        if r is None:
            lines.append(markdown_row([name, "not reached", "", "", ""]))
            continue
        cells = [r["updates"], f"{r['frames']:,}", f"{r['train_time_s']:.1f}", f"{100 * r['success_rate']:.1f}"]
        lines.append(markdown_row([name, *cells]))
    low = hits["lowest_after_top"]
    plot_eval_history(history, fig_dir / "eval_history.png")
    md += [
        f"{len(history)} periodic deterministic evaluations (`{EVAL_HISTORY_CSV}`; training time excludes them):\n",
        "\n".join(lines) + "\n",
    ]
    if low is not None:
        md.append(f"Lowest after the first {TARGET_MARKS[-1]:.0%}: {100 * low:.1f}%.\n")
    return md + ["![Deterministic success against updates and frames](figures/eval_history.png)\n"]


def _data_efficiency_section(ours: list[dict], history: list[dict], fig_dir: Path) -> list[str]:
    """This run's success against frames beside the reference log's rolling training success at its frames."""
    groups = [CurveGroup(REFERENCE_LABEL, [training_curve(load_reference())], kind="train")]
    if history:
        groups.append(CurveGroup("this run (deterministic evaluations)", [history_curve(history)]))
    elif len(ours) >= ROLLING_WINDOW:
        groups.append(CurveGroup("this run (training success)", [training_curve(ours)], kind="train"))
    plot_efficiency(groups, fig_dir / "data_efficiency.png")
    return [
        "## Beside the reference log, in frames of experience\n",
        "The reference log has no evaluations: its line (dashed) is its rolling training success "
        f"({ROLLING_WINDOW} episodes) at its cumulative env steps. '-': past the run's last frame.\n",
        efficiency_markdown(groups),
        "![Success against environment frames](figures/data_efficiency.png)\n",
    ]


def _events_line(rows: list[dict]) -> str:
    events = Counter(r["event"] for r in rows)
    if not events:
        return ""
    return "Training episodes by ending event: " + ", ".join(f"{n} {c}" for n, c in events.most_common()) + ".\n"
