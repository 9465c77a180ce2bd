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

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from uav_snn_rl.reporting.blocks import (BLOCKS, METRICS, OUTSIDE_MARK, PAPER_SUMMARY, PAPER_TABLE2, block_label,
                                         block_table, format_block_markdown, outside_paper_range, summary)
from uav_snn_rl.reporting.reference import load_reference
from uav_snn_rl.reporting.stats import rolling_mean, wilson_interval

ROLLING_WINDOW = 100
# The task geometry of the paper's Table 1 (the env's defaults): window planes, window centre, box side.
WINDOW_PLANES = (60.0, 70.0, 80.0)
WINDOW_CENTRE = (50.0, 50.0)
BOX = 100.0

OURS_COLOR, REF_COLOR, PAPER_COLOR = "tab:blue", "tab:orange", "0.45"
EPISODE_COLUMNS = ("episode", "reward", "steps", "windows_passed", "success", "window_size", "event")

# (block_table key, file name, title, y label) for the paper's Figures 3-5, plus windows passed from Table 2.
BLOCK_FIGURES = (
    ("mean_reward", "block_reward.png", "Average episode reward per training block", "mean episode reward"),
    ("success_pct", "block_success.png", "Success rate per training block", "success rate (%)"),
    ("mean_steps", "block_steps.png", "Average episode length per training block", "mean episode length (steps)"),
    ("mean_windows", "block_windows.png", "Average windows passed per training block",
     "mean windows passed (of 3)"),
)


def read_episodes(path: str | Path) -> list[dict]:
    """``episodes.csv`` rows with numeric types, sorted by episode."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in EPISODE_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = []
        for r in reader:
            try:
                rows.append({
                    "episode": int(r["episode"]),
                    "reward": float(r["reward"]),
                    "steps": int(r["steps"]),
                    "windows_passed": int(r["windows_passed"]),
                    "success": int(r["success"]),
                    "window_size": float(r["window_size"]),
                    "event": r["event"],
                })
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
    return "–" if value is None else spec.format(value)


def _save(fig: Figure, path: Path, trim: bool = False) -> None:
    """Render with Agg; ``trim`` crops a figure laid out by hand (constrained layouts already fit)."""
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110, bbox_inches="tight" if trim else None)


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
            ax.annotate(f"{block[key]:.{digits}f}\nn={block['n']}", (x, block[key]), xytext=(0, 2), zorder=5,
                        textcoords="offset points", ha="center", va="bottom", fontsize=7)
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
    handles = [Patch(color=OURS_COLOR, label="this run"), Patch(color=REF_COLOR, label="reference log"),
               Patch(color=PAPER_COLOR, alpha=0.3, label="paper's claimed range (Table 2)")]
    ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3)
    _save(fig, path)


def plot_learning_curves(ours: list[dict], ref: list[dict], path: Path) -> None:
    """Per-episode reward, success, windows passed and length, each with a rolling mean, this run and reference."""
    panels = (
        ("reward", "Episode reward", "episode reward", 1.0),
        ("success", "Success rate", "success rate (%)", 100.0),
        ("windows_passed", "Windows passed", "windows passed (of 3)", 1.0),
        ("steps", "Episode length", "episode length (steps)", 1.0),
    )
    fig = Figure(figsize=(10, 12), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True)
    ours_ep = [r["episode"] for r in ours]
    ref_ep = [r["episode"] for r in ref]
    for ax, (key, title, ylabel, scale) in zip(axes, panels):
        ours_v = [r[key] * scale for r in ours]
        ref_v = [r[key] * scale for r in ref]
        if key != "success":  # 0/100 dots would only hide the rate curve
            ax.scatter(ours_ep, ours_v, s=4, color=OURS_COLOR, alpha=0.3, zorder=2, label="this run, per episode")
        ax.plot(ref_ep, rolling_mean(ref_v, ROLLING_WINDOW), color=REF_COLOR, linewidth=1.4,
                label=f"reference log, rolling mean ({ROLLING_WINDOW})")
        ax.plot(ours_ep, rolling_mean(ours_v, ROLLING_WINDOW), color=OURS_COLOR, linewidth=1.8, zorder=3,
                label=f"this run, rolling mean ({ROLLING_WINDOW})")
        for first, _ in BLOCKS[1:]:
            ax.axvline(first - 0.5, color="0.7", linestyle=":", linewidth=0.9)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
    axes[-1].set_xlabel("episode (dotted lines: block boundaries)")
    fig.suptitle(f"Learning curves: this run and the reference log (rolling mean over {ROLLING_WINDOW} episodes)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    _save(fig, path)


def plot_window_size(ours: list[dict], ref: list[dict], path: Path) -> None:
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    ax = fig.add_subplot()
    # a wide reference line under a dashed one: the two schedules often coincide
    ax.plot([r["episode"] for r in ref], [r["window_size"] for r in ref], color=REF_COLOR, linewidth=4, alpha=0.6,
            label="reference log")
    ax.plot([r["episode"] for r in ours], [r["window_size"] for r in ours], color=OURS_COLOR, linewidth=1.6,
            linestyle="--", marker="." if len(ours) < 50 else None, label="this run")
    ax.set_xlabel("episode")
    ax.set_ylabel("window side length (env units)")
    ax.set_title("Window size over training (curriculum)")
    ax.legend(fontsize=8)
    _save(fig, path)


def _window_sides(window_size) -> tuple[float, float]:
    """(height along z, width along y) from a scalar or a [height, width] pair."""
    if isinstance(window_size, (int, float)):
        return float(window_size), float(window_size)
    height, width = window_size
    return float(height), float(width)


def plot_trajectories(trajectories: Sequence[Mapping], window_size, path: Path) -> None:
    """Evaluation flights in 3-D, plus top (x-y) and side (x-z) views where passing a window is easy to judge."""
    height, width = _window_sides(window_size)
    cy, cz = WINDOW_CENTRE
    # a fixed layout: the constrained engine misplaces the 3-D axis labels
    fig = Figure(figsize=(17, 6))
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.17, top=0.86, wspace=0.28)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.25, 1, 1))
    ax3d = fig.add_subplot(grid[0], projection="3d")
    ax_top = fig.add_subplot(grid[1])
    ax_side = fig.add_subplot(grid[2])
    for x in WINDOW_PLANES:
        ys = [cy - width / 2, cy + width / 2, cy + width / 2, cy - width / 2]
        zs = [cz - height / 2, cz - height / 2, cz + height / 2, cz + height / 2]
        frame = [list(zip([x] * 4, ys, zs))]
        ax3d.add_collection3d(Poly3DCollection(frame, facecolor="tab:gray", alpha=0.3, edgecolor="black",
                                               linewidth=1.2))
        ax_top.plot([x, x], [cy - width / 2, cy + width / 2], color="black", linewidth=3)
        ax_side.plot([x, x], [cz - height / 2, cz + height / 2], color="black", linewidth=3)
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
    ax3d.set(xlim=(0, BOX), ylim=(0, BOX), zlim=(0, BOX), xlabel="x (env units)", ylabel="y (env units)",
             zlabel="z (env units)", title="3-D view")
    for ax, vertical in ((ax_top, "y"), (ax_side, "z")):
        ax.set(xlim=(0, BOX), ylim=(0, BOX), xlabel="x (env units)", ylabel=f"{vertical} (env units)")
        ax.set_aspect("equal")
    ax_top.set_title("top view (x-y)")
    ax_side.set_title("side view (x-z)")
    handles = [Line2D([], [], color="tab:green", label=f"success ({counts[True]})"),
               Line2D([], [], color="tab:red", label=f"failure ({counts[False]})"),
               Patch(facecolor="tab:gray", alpha=0.4, edgecolor="black",
                     label=f"windows {height:g} x {width:g} at x = {', '.join(f'{x:g}' for x in WINDOW_PLANES)}")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=9)
    fig.suptitle(f"Evaluation trajectories ({sum(counts.values())} episodes; box [0, {BOX:g}]³)")
    _save(fig, path, trim=True)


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
    policies = {str(result.get("policy", "evaluated policy")): result, **result.get("baselines", {})}
    names = list(policies)
    lines = ["| Metric | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]

    def row(label: str, cells: Sequence[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    row("Episodes", [_fmt(p.get("episodes"), "{}") for p in policies.values()])
    row("Success rate (%) [Wilson 95% CI]", [_success_cell(p) for p in policies.values()])
    row("Avg. reward", [_fmt(p.get("mean_reward")) for p in policies.values()])
    row("Avg. windows passed", [_fmt(p.get("mean_windows_passed")) for p in policies.values()])
    row("Avg. episode length, all (steps)", [_fmt(p.get("mean_steps")) for p in policies.values()])
    row("Avg. episode length, successful (steps)", [_fmt(p.get("mean_steps_success")) for p in policies.values()])
    if any("time_optimal_steps" in p for p in policies.values()):
        row("Time-optimal length (steps)", [_fmt(p.get("time_optimal_steps"), "{}") for p in policies.values()])
    if any("deterministic" in p for p in policies.values()):
        row("Deterministic actions", [{True: "yes", False: "no"}.get(p.get("deterministic"), "–")
                                      for p in policies.values()])
    events = sorted({e for p in policies.values() for e in p.get("events", {})})
    for event in events:
        row(f"Ending event: {event}", [str(p.get("events", {}).get(event, 0)) for p in policies.values()])
    out = ["\n".join(lines) + "\n"]

    spikes = result.get("spikes")
    if spikes:
        spike_lines = ["| Layer | spikes / decision | spikes / episode | firing rate (per neuron per step) | "
                       "firing rate (Hz) | temporal sparsity | silent fraction |",
                       "|---|---:|---:|---:|---:|---:|---:|"]
        for layer, s in spikes.items():
            if not isinstance(s, Mapping):  # "time_base", "decisions"
                continue
            cells = [_fmt(s.get(k), "{:.4g}") for k in ("spikes_per_decision", "spikes_per_episode",
                                                         "firing_rate_per_step", "firing_rate_hz",
                                                         "temporal_sparsity", "silent_fraction")]
            spike_lines.append(f"| {layer} | " + " | ".join(cells) + " |")
        base = spikes.get("time_base", "")
        out.append(f"Spiking activity of the evaluated policy ({base}; temporal sparsity = share of SNN steps "
                   "with no spike in the layer; silent = neurons that never fired):\n\n"
                   + "\n".join(spike_lines) + "\n")

    energy = result.get("energy")
    if energy:
        snn, ann = energy.get("snn_pj_per_decision"), energy.get("ann_pj_per_decision")
        energy_lines = ["| Estimate | value |", "|---|---:|",
                        f"| SNN energy per decision (pJ) | {_fmt(snn, '{:,.1f}')} |",
                        f"| ANN energy per decision, same layers (pJ) | {_fmt(ann, '{:,.1f}')} |"]
        if snn and ann:
            energy_lines.append(f"| ANN / SNN | {ann / snn:.2f} |")
        text = "Energy estimate:\n\n" + "\n".join(energy_lines) + "\n"
        if energy.get("formula"):
            text += f"\nFormula: `{energy['formula']}`\n"
        out.append(text)
    return "\n".join(out)


# ----------------------------------------------------------------------------------------------- report


def write_report(run_dir: str | Path) -> Path:
    """Write ``report.md`` and its figures for a run directory holding ``episodes.csv`` (and maybe ``eval.json``)."""
    run_dir = Path(run_dir)
    ours = read_episodes(run_dir / "episodes.csv")
    ref = load_reference()
    eval_path = run_dir / "eval.json"
    result = read_eval(eval_path) if eval_path.is_file() else None
    fig_dir = run_dir / "figures"
    fig_dir.mkdir(exist_ok=True)

    ours_blocks, ref_blocks = block_table(ours), block_table(ref)
    for key, name, title, ylabel in BLOCK_FIGURES:
        plot_block_metric(key, title, ylabel, ours_blocks, ref_blocks, fig_dir / name)
    plot_learning_curves(ours, ref, fig_dir / "learning_curves.png")
    plot_window_size(ours, ref, fig_dir / "window_size.png")

    ours_out, ours_cells = _count_outside(ours_blocks)
    ref_out, ref_cells = _count_outside(ref_blocks)
    events = Counter(r["event"] for r in ours)
    md = [
        f"# Training report: `{run_dir.name}`\n",
        f"{len(ours)} training episodes from `episodes.csv`"
        + (f", last window size {ours[-1]['window_size']:g}" if ours else "")
        + ("; evaluation from `eval.json`." if result is not None else "; no `eval.json`.") + "\n",
        "The reference log is the reference implementation's 3000-episode training run (seed 7); the paper's "
        "figures are those of section 4.2 and Table 2.\n",
        "## Overall training performance (section 4.2)\n",
        summary_markdown(summary(ours), summary(ref)),
    ]
    if events:
        md.append("Training episodes by ending event: "
                  + ", ".join(f"{name} {count}" for name, count in events.most_common()) + ".\n")
    md += [
        "## Performance by training block (Table 2)\n",
        format_block_markdown({"this run": ours_blocks, "reference log": ref_blocks}),
        f"{OUTSIDE_MARK} outside the paper's claimed range. This run: {ours_out} of {ours_cells} block values "
        f"outside; reference log: {ref_out} of {ref_cells}. \"Episodes present\" counts the episodes of each "
        "block that the run has reached. Table 2's success midpoints imply an overall training success rate of "
        f"{100 * table2_implied_success_rate():.1f}%, against the {100 * PAPER_SUMMARY['success_rate']:.2f}% "
        "reported in section 4.2 (and found in the reference log).\n",
    ]
    md += [f"![{title}](figures/{name})\n" for _, name, title, _ in BLOCK_FIGURES]
    md += [
        "## Learning curves\n",
        "![Learning curves](figures/learning_curves.png)\n",
        "## Curriculum\n",
        "![Window size over training](figures/window_size.png)\n",
    ]
    if result is not None:
        md += ["## Evaluation\n", evaluation_markdown(result)]
        if result.get("trajectories") and result.get("window_size") is not None:
            plot_trajectories(result["trajectories"], result["window_size"], fig_dir / "trajectories_3d.png")
            md.append("![Evaluation trajectories](figures/trajectories_3d.png)\n")
    report = run_dir / "report.md"
    report.write_text("\n".join(md), encoding="utf-8")
    return report
