"""The run report: ``RUN_DIR/report.md`` and ``RUN_DIR/figures/*.png``, set beside the reference run and the paper.

Figures are drawn on bare ``matplotlib.figure.Figure`` objects with the Agg canvas, so writing a report
never touches pyplot's global state or needs a display.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from uav_snn_rl.envs.render import corridor_walls, draw_scene, window_extent
from uav_snn_rl.reporting.blocks import (
    BLOCKS,
    METRICS,
    MISSING,
    OUTSIDE_MARK,
    PAPER_SUMMARY,
    PAPER_TABLE2,
    block_label,
    block_table,
    format_block_markdown,
    outside_paper_range,
    summary,
)
from uav_snn_rl.reporting.reference import load_reference
from uav_snn_rl.reporting.stats import ROLLING_WINDOW, rolling_mean, wilson_interval
from uav_snn_rl.runfiles import (
    EPISODE_TYPES,
    EPISODES_CSV,
    EVAL_JSON,
    FIGURES_DIR,
    FINAL_CHECKPOINT,
    FLIGHTS_GIF,
    HYDRA_CONFIG,
    REPORT_MD,
    REQUIRED_EPISODE_COLUMNS,
)

if TYPE_CHECKING:
    from uav_snn_rl.envs import TaskParams

OURS_COLOR, REF_COLOR, PAPER_COLOR = "tab:blue", "tab:orange", "0.45"

# (block_table key, file name, title, y label) for the paper's Figures 3-5, plus windows passed from Table 2.
BLOCK_FIGURES = (
    ("mean_reward", "block_reward.png", "Average episode reward per training block", "mean episode reward"),
    ("success_pct", "block_success.png", "Success rate per training block", "success rate (%)"),
    ("mean_steps", "block_steps.png", "Average episode length per training block", "mean episode length (steps)"),
    ("mean_windows", "block_windows.png", "Average windows passed per training block", "mean windows passed (of 3)"),
)

# (episode key, title, y label, scale) of the learning-curve panels, top to bottom.
CURVE_PANELS = (
    ("reward", "Episode reward", "episode reward", 1.0),
    ("success", "Success rate", "success rate (%)", 100.0),
    ("windows_passed", "Windows passed", "windows passed (of 3)", 1.0),
    ("steps", "Episode length", "episode length (steps)", 1.0),
)


def read_episodes(path: str | Path) -> list[dict]:
    """``episodes.csv`` rows with numeric types, sorted by episode."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in REQUIRED_EPISODE_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = []
        for r in reader:
            try:
                rows.append({**{c: convert(r[c]) for c, convert in EPISODE_TYPES.items()}, "event": r["event"]})
            except (TypeError, ValueError) as exc:  # a short row gives None, a bad field a ValueError
                raise ValueError(f"{path}, line {reader.line_num}: {exc}") from None
    return sorted(rows, key=lambda r: r["episode"])


def read_eval(path: str | Path) -> dict:
    try:
        result = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(result, dict) or "success_rate" not in result:
        raise ValueError(f"{path}: expected a JSON object with at least 'success_rate'")
    return result


def _fmt(value: float | int | None, spec: str = "{:.2f}") -> str:
    return MISSING if value is None else spec.format(value)


def save_figure(fig: Figure, path: Path, trim: bool = False) -> None:
    """Render with Agg; ``trim`` crops a figure laid out by hand (constrained layouts already fit)."""
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110, bbox_inches="tight" if trim else None)


# ------------------------------------------------------------------------------------------ task geometry


def run_task_params(run_dir: str | Path, result: Mapping | None = None) -> TaskParams:
    """The task a run flew, for its figures: the env section of its ``.hydra/config.yaml``, else the env config
    of its checkpoint (``eval.json``'s, else ``checkpoints/final.pt``), else the env's defaults."""
    from uav_snn_rl.envs import TaskParams, task_params

    run_dir = Path(run_dir)
    env = _hydra_env_config(run_dir / HYDRA_CONFIG)
    if env is None:
        checkpoints = [Path(result["checkpoint"])] if result and result.get("checkpoint") else []
        for path in (*checkpoints, run_dir / FINAL_CHECKPOINT):
            env = _checkpoint_env_config(path)
            if env is not None:
                break
    return TaskParams() if env is None else task_params(env)


def _hydra_env_config(path: Path) -> dict | None:
    """The resolved ``env`` section of a Hydra config file (an evaluation's config has none)."""
    if not path.is_file():
        return None
    import yaml
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        cfg = OmegaConf.load(path)
        env = cfg.get("env") if OmegaConf.is_dict(cfg) else None
        return OmegaConf.to_container(env, resolve=True) if OmegaConf.is_dict(env) else None
    except (OSError, yaml.YAMLError, OmegaConfBaseException):  # unreadable: the next source
        return None


def _checkpoint_env_config(path: Path) -> dict | None:
    if not path.is_file():
        return None
    from uav_snn_rl.checkpoint import CheckpointError, load_checkpoint

    try:
        env = load_checkpoint(path).get("env_config")
    except CheckpointError:  # unreadable: the next source
        return None
    return dict(env) if isinstance(env, Mapping) else None


# ---------------------------------------------------------------------------------------------- figures


def plot_block_metric(key: str, title: str, ylabel: str, ours: list[dict], ref: list[dict], path: Path) -> None:
    """Grouped bars per block (this run, reference log) with the paper's claimed range as a shaded band."""
    fig = Figure(figsize=(8, 4.8), layout="constrained")
    ax = fig.add_subplot()
    xs = range(len(ours))
    width = 0.38
    digits = next(d for k, _, d, _ in METRICS if k == key)
    for i, (b_ours, b_ref) in enumerate(zip(ours, ref)):
        for offset, block, color in ((-width / 2, b_ours, OURS_COLOR), (width / 2, b_ref, REF_COLOR)):
            x = i + offset
            if block[key] is None:
                ax.text(x, 0, "n=0", ha="center", va="bottom", fontsize=8, color=color)
                continue
            ax.bar(x, block[key], width, color=color)
            ax.annotate(
                f"{block[key]:.{digits}f}\nn={block['n']}",
                (x, block[key]),
                xytext=(0, 2),
                zorder=5,
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=7,
            )
        lo, hi = PAPER_TABLE2[key][i]
        ax.fill_between([i - 0.48, i + 0.48], lo, hi, color=PAPER_COLOR, alpha=0.3, zorder=3, linewidth=0)
    ax.axhline(0, color="black", linewidth=0.6)
    ax.set_xticks(list(xs), [block_label(b["first"], b["last"]) for b in ours])
    ax.set_xlabel("training block (episodes)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.margins(y=0.18)
    if key == "success_pct":
        ax.set_ylim(0, 110)
    handles = [
        Patch(color=OURS_COLOR, label="this run"),
        Patch(color=REF_COLOR, label="reference log"),
        Patch(color=PAPER_COLOR, alpha=0.3, label="paper's claimed range (Table 2)"),
    ]
    ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3)
    save_figure(fig, path)


def plot_learning_curves(ours: list[dict], ref: list[dict], path: Path) -> None:
    """Per-episode reward, success, windows passed and length, each with a rolling mean, this run and reference."""
    fig = Figure(figsize=(10, 12), layout="constrained")
    axes = fig.subplots(len(CURVE_PANELS), 1, sharex=True)
    ours_ep = [r["episode"] for r in ours]
    ref_ep = [r["episode"] for r in ref]
    for ax, (key, title, ylabel, scale) in zip(axes, CURVE_PANELS):
        ours_v = [r[key] * scale for r in ours]
        ref_v = [r[key] * scale for r in ref]
        if key != "success":  # 0/100 dots would only hide the rate curve
            ax.scatter(ours_ep, ours_v, s=4, color=OURS_COLOR, alpha=0.3, zorder=2, label="this run, per episode")
        ax.plot(
            ref_ep,
            rolling_mean(ref_v, ROLLING_WINDOW),
            color=REF_COLOR,
            linewidth=1.4,
            label=f"reference log, rolling mean ({ROLLING_WINDOW})",
        )
        ax.plot(
            ours_ep,
            rolling_mean(ours_v, ROLLING_WINDOW),
            color=OURS_COLOR,
            linewidth=1.8,
            zorder=3,
            label=f"this run, rolling mean ({ROLLING_WINDOW})",
        )
        for first, _ in BLOCKS[1:]:
            ax.axvline(first - 0.5, color="0.7", linestyle=":", linewidth=0.9)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
    axes[-1].set_xlabel("episode (dotted lines: block boundaries)")
    fig.suptitle(f"Learning curves: this run and the reference log (rolling mean over {ROLLING_WINDOW} episodes)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    save_figure(fig, path)


def plot_window_size(ours: list[dict], ref: list[dict], path: Path) -> None:
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    ax = fig.add_subplot()
    # a wide reference line under a dashed one: the two schedules often coincide
    ax.plot(
        [r["episode"] for r in ref],
        [r["window_size"] for r in ref],
        color=REF_COLOR,
        linewidth=4,
        alpha=0.6,
        label="reference log",
    )
    ax.plot(
        [r["episode"] for r in ours],
        [r["window_size"] for r in ours],
        color=OURS_COLOR,
        linewidth=1.6,
        linestyle="--",
        marker="." if len(ours) < 50 else None,
        label="this run",
    )
    ax.set_xlabel("episode")
    ax.set_ylabel("window side length (env units)")
    ax.set_title("Window size over training (curriculum)")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def plot_trajectories(trajectories: Sequence[Mapping], params: TaskParams, window_size, path: Path) -> None:
    """Evaluation flights in 3-D, plus top (x-y) and side (x-z) views where passing a window is easy to judge;
    the task geometry (window planes, centre, box) is the run's own."""
    # a fixed layout: the constrained engine misplaces the 3-D axis labels
    fig = Figure(figsize=(17, 6))
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.17, top=0.86, wspace=0.28)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.25, 1, 1))
    ax3d = fig.add_subplot(grid[0], projection="3d")
    ax_top = fig.add_subplot(grid[1])
    ax_side = fig.add_subplot(grid[2])
    family = bool(trajectories) and trajectories[0].get("layout") is not None
    if family:  # task-family flights: each drawn with its own openings and walls, in its colour
        draw_scene(ax3d, params, window_size, trajectories[0]["layout"])
        _draw_track_bars(ax_top, ax_side, trajectories)
    else:
        draw_scene(ax3d, params, window_size)  # the same scene as the env's frames and flights.gif
        _draw_window_bars(ax_top, ax_side, params, window_size)
    counts = _draw_flights(ax3d, ax_top, ax_side, trajectories)
    _label_trajectory_axes(ax3d, ax_top, ax_side, params.box)
    handles = [
        Line2D([], [], color="tab:green", label=f"success ({counts[True]})"),
        Line2D([], [], color="tab:red", label=f"failure ({counts[False]})"),
    ]
    if family:
        handles.append(Line2D([], [], color="0.3", lw=2.5, label="each flight's openings (bars) and walls (dashed)"))
    else:
        width, height = window_extent(params, window_size)
        planes = ", ".join(f"{x:g}" for x in params.planes)
        label = f"windows {width:g} x {height:g} at x = {planes}"
        handles.append(Patch(facecolor="steelblue", alpha=0.3, edgecolor="tab:blue", label=label))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=9)
    fig.suptitle(f"Evaluation trajectories ({sum(counts.values())} episodes; box [0, {params.box:g}]³)")
    save_figure(fig, path, trim=True)


def _draw_window_bars(ax_top, ax_side, params: TaskParams, window_size) -> None:
    """Each opening as a bar across its plane in the top (y) and side (z) views."""
    width, height = window_extent(params, window_size)
    cy, cz = params.window_center_y, params.window_center_z
    for x in params.planes:
        ax_top.plot([x, x], [cy - width / 2, cy + width / 2], color="black", linewidth=3)
        ax_side.plot([x, x], [cz - height / 2, cz + height / 2], color="black", linewidth=3)


def _draw_track_bars(ax_top, ax_side, trajectories: Sequence[Mapping]) -> None:
    """Each flight's openings as bars across their planes (top: y, side: z) and its walls as dashed lines,
    in the flight's colour (several flights of one level have different layouts)."""
    for traj in trajectories:
        color = "tab:green" if traj["success"] else "tab:red"
        for plane in traj["layout"]:
            for o in plane["openings"]:
                ax_top.plot(
                    [plane["x"]] * 2, [o["y"] - o["w"] / 2, o["y"] + o["w"] / 2], color=color, lw=2.5, alpha=0.5
                )
                ax_side.plot(
                    [plane["x"]] * 2, [o["z"] - o["h"] / 2, o["z"] + o["h"] / 2], color=color, lw=2.5, alpha=0.5
                )
        for x0, x1, side, pos in corridor_walls(traj["layout"]):
            ax = ax_top if side in ("left", "right") else ax_side
            ax.plot([x0, x1], [pos, pos], color=color, lw=1, ls="--", alpha=0.6)


def _draw_flights(ax3d, ax_top, ax_side, trajectories: Sequence[Mapping]) -> Counter:
    """Each flight in the three views, green when it succeeded; the count of each outcome."""
    counts = Counter()
    for traj in trajectories:
        xyz = traj["xyz"]
        if not xyz:
            continue
        ok = bool(traj["success"])
        counts[ok] += 1
        color = "tab:green" if ok else "tab:red"
        xs, ys, zs = zip(*xyz)
        ax3d.plot(xs, ys, zs, color=color, linewidth=1, alpha=0.8)
        ax3d.scatter(xs[:1], ys[:1], zs[:1], color=color, s=8)
        ax_top.plot(xs, ys, color=color, linewidth=1, alpha=0.8)
        ax_side.plot(xs, zs, color=color, linewidth=1, alpha=0.8)
    return counts


def _label_trajectory_axes(ax3d, ax_top, ax_side, box: float) -> None:
    ax3d.set(
        xlim=(0, box),
        ylim=(0, box),
        zlim=(0, box),
        xlabel="x (env units)",
        ylabel="y (env units)",
        zlabel="z (env units)",
        title="3-D view",
    )
    for ax, vertical in ((ax_top, "y"), (ax_side, "z")):
        ax.set(xlim=(0, box), ylim=(0, box), xlabel="x (env units)", ylabel=f"{vertical} (env units)")
        ax.set_aspect("equal")
    ax_top.set_title("top view (x-y)")
    ax_side.set_title("side view (x-z)")


# --------------------------------------------------------------------------------------------- markdown


def summary_markdown(ours: dict, ref: dict) -> str:
    """Section 4.2's overall figures: this run, the reference log, and the paper's claim."""
    rows = (
        ("Episodes", "episodes", "{:d}", 1),
        ("Full successes", "successes", "{:d}", 1),
        ("Success rate (%)", "success_rate", "{:.2f}", 100),
        ("Avg. reward", "mean_reward", "{:.2f}", 1),
        ("Avg. episode length (steps)", "mean_steps", "{:.2f}", 1),
        ("Avg. windows passed", "mean_windows_passed", "{:.2f}", 1),
    )
    lines = ["| Metric | this run | reference log | paper (§4.2) |", "|---|---:|---:|---:|"]
    for label, key, spec, scale in rows:
        cells = [_fmt(None if s[key] is None else s[key] * scale, spec) for s in (ours, ref, PAPER_SUMMARY)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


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


# ----------------------------------------------------------------------------------------------- report


def write_report(run_dir: str | Path) -> Path:
    """Write ``report.md`` and its figures for a run directory holding ``episodes.csv`` (and maybe ``eval.json``,
    ``flights.gif``)."""
    run_dir = Path(run_dir)
    ours = read_episodes(run_dir / EPISODES_CSV)
    ref = load_reference()
    eval_path = run_dir / EVAL_JSON
    result = read_eval(eval_path) if eval_path.is_file() else None
    fig_dir = run_dir / FIGURES_DIR
    fig_dir.mkdir(exist_ok=True)

    ours_blocks, ref_blocks = block_table(ours), block_table(ref)
    _training_figures(ours, ref, ours_blocks, ref_blocks, fig_dir)
    md = _intro_markdown(run_dir, ours, result)
    md += _training_markdown(ours, ref, ours_blocks, ref_blocks)
    if result is not None:
        md += _evaluation_section(run_dir, result, fig_dir)
    if (run_dir / FLIGHTS_GIF).is_file():
        md += ["## Evaluation flights\n", f"![Evaluation flights]({FLIGHTS_GIF})\n"]
    report = run_dir / REPORT_MD
    report.write_text("\n".join(md), encoding="utf-8")
    return report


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
    events = Counter(r["event"] for r in ours)
    if events:
        md.append(
            "Training episodes by ending event: "
            + ", ".join(f"{name} {count}" for name, count in events.most_common())
            + ".\n"
        )
    md += [
        "## Performance by training block (Table 2)\n",
        format_block_markdown({"this run": ours_blocks, "reference log": ref_blocks}),
        _outside_note(ours_blocks, ref_blocks),
    ]
    md += [f"![{title}](figures/{name})\n" for _, name, title, _ in BLOCK_FIGURES]
    md += [
        "## Learning curves\n",
        "![Learning curves](figures/learning_curves.png)\n",
        "## Curriculum\n",
        "![Window size over training](figures/window_size.png)\n",
    ]
    return md


def _outside_note(ours_blocks: list[dict], ref_blocks: list[dict]) -> str:
    ours_out, ours_cells = _count_outside(ours_blocks)
    ref_out, ref_cells = _count_outside(ref_blocks)
    return (
        f"{OUTSIDE_MARK} outside the paper's claimed range. This run: {ours_out} of {ours_cells} block values "
        f'outside; reference log: {ref_out} of {ref_cells}. "Episodes present" counts the episodes of each '
        "block that the run has reached. Table 2's success midpoints imply an overall training success rate of "
        f"{100 * table2_implied_success_rate():.1f}%, against the {100 * PAPER_SUMMARY['success_rate']:.2f}% "
        "reported in section 4.2 (and found in the reference log).\n"
    )


def _evaluation_section(run_dir: Path, result: Mapping, fig_dir: Path) -> list[str]:
    """The evaluation tables, and the trajectories drawn in the run's own task geometry when eval.json has them."""
    md = ["## Evaluation\n", evaluation_markdown(result)]
    if result.get("trajectories") and result.get("window_size") is not None:
        params = run_task_params(run_dir, result)
        plot_trajectories(result["trajectories"], params, result["window_size"], fig_dir / "trajectories_3d.png")
        md.append("![Evaluation trajectories](figures/trajectories_3d.png)\n")
    return md
