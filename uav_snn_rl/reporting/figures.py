"""The reports' figures, drawn on bare ``matplotlib.figure.Figure`` objects with the Agg canvas, so writing a
report never touches pyplot's global state or needs a display: a run's training blocks, learning curves,
curriculum and evaluation flights; a sweep's rolling success per group; success against frames.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from uav_snn_rl.envs.render import corridor_walls, draw_scene, window_extent
from uav_snn_rl.reporting.blocks import BLOCKS, METRICS, PAPER_TABLE2, block_label
from uav_snn_rl.reporting.runs import Group, group_curve
from uav_snn_rl.reporting.stats import ROLLING_WINDOW, SUCCESS_THRESHOLD, rolling_mean

if TYPE_CHECKING:
    from uav_snn_rl.envs import TaskParams
    from uav_snn_rl.reporting.efficiency import CurveGroup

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


def save_figure(fig: Figure, path: Path, trim: bool = False) -> None:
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


def plot_learning_curves(ours: list[dict], ref: list[dict] | None, path: Path) -> None:
    """Per-episode reward, success, windows passed and length, each with a rolling mean, this run and the
    reference log on the paper's training blocks; without ``ref`` (a batched run) this run alone."""
    fig = Figure(figsize=(10, 12), layout="constrained")
    axes = fig.subplots(len(CURVE_PANELS), 1, sharex=True)
    ours_ep = [r["episode"] for r in ours]
    for ax, (key, title, ylabel, scale) in zip(axes, CURVE_PANELS):
        ours_v = [r[key] * scale for r in ours]
        if key != "success":  # 0/100 dots would only hide the rate curve
            ax.scatter(ours_ep, ours_v, s=4, color=OURS_COLOR, alpha=0.3, zorder=2, label="this run, per episode")
        if ref is not None:
            ax.plot(
                [r["episode"] for r in ref],
                rolling_mean([r[key] * scale for r in ref], ROLLING_WINDOW),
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
        for first, _ in BLOCKS[1:] if ref is not None else ():
            ax.axvline(first - 0.5, color="0.7", linestyle=":", linewidth=0.9)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
    axes[-1].set_xlabel("episode (dotted lines: block boundaries)" if ref is not None else "training episode")
    against = "this run and the reference log" if ref is not None else "this run's training episodes"
    fig.suptitle(f"Learning curves: {against} (rolling mean over {ROLLING_WINDOW} episodes)")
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
        if traj.get("attitude"):  # the quadrotor: its arms and thrust axis every 10 steps
            from uav_snn_rl.envs.render import draw_body

            for i in range(0, len(xyz), 10):
                draw_body(ax3d, xyz[i], traj["attitude"][i], color, lw=0.7)
        ax_top.plot(xs, ys, color=color, linewidth=1, alpha=0.8)
        ax_side.plot(xs, zs, color=color, linewidth=1, alpha=0.8)
    return counts


def _label_trajectory_axes(ax3d, ax_top, ax_side, box: float) -> None:
    limits = {f"{axis}lim": (0, box) for axis in "xyz"}
    ax3d.set(**limits, **{f"{axis}label": f"{axis} (env units)" for axis in "xyz"}, title="3-D view")
    for ax, vertical in ((ax_top, "y"), (ax_side, "z")):
        ax.set(xlim=(0, box), ylim=(0, box), xlabel="x (env units)", ylabel=f"{vertical} (env units)")
        ax.set_aspect("equal")
    ax_top.set_title("top view (x-y)")
    ax_side.set_title("side view (x-z)")


def plot_group_curves(groups: Sequence[Group], path: Path, title: str) -> None:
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


def _seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n != 1 else "")


def plot_efficiency(groups: Sequence[CurveGroup], path: str | Path, title: str = "") -> None:
    """One line per group (mean over seeds) with its min-max band; training-success curves dashed."""
    fig = Figure(figsize=(9.5, 5.4), layout="constrained")
    ax = fig.add_subplot()
    for i, g in enumerate(groups):
        x, mean, low, high = g.band()
        color = f"C{i % 10}"
        style = "--" if g.kind == "train" else "-"
        ax.plot(x / 1000, mean, style, color=color, lw=1.9, label=f"{g.label} ({_seeds(len(g.curves))})")
        if len(g.curves) > 1:
            ax.fill_between(x / 1000, low, high, color=color, alpha=0.07, lw=0)
    ax.set_xlabel("environment frames (thousands)")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or "Deterministic success against environment frames (band: min-max over seeds)")
    save_figure(fig, Path(path))


def plot_success_seconds(histories: Mapping[str, Sequence[Mapping]], path: str | Path) -> None:
    """Deterministic success against training seconds (evaluation excluded), one line per run's eval history."""
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for name, rows in histories.items():
        ax.plot([r["train_time_s"] for r in rows], [100 * r["success_rate"] for r in rows], marker=".", label=name)
    ax.axhline(99, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("training time, s (evaluation excluded)")
    ax.set_ylabel("deterministic success, % (1000 episodes)")
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=120)


def plot_eval_history(history: Sequence[Mapping], path: Path) -> None:
    """A batched run's deterministic success at each periodic evaluation, against updates (frames on top)."""
    fig = Figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.add_subplot()
    updates = [r["updates"] for r in history]
    ax.plot(updates, [100 * r["success_rate"] for r in history], color=OURS_COLOR, lw=1.6, marker=".", ms=3)
    per_update = history[-1]["frames"] / max(history[-1]["updates"], 1)  # a batched run's fixed batch size
    top = ax.secondary_xaxis("top", functions=(lambda u: u * per_update / 1000, lambda f: f * 1000 / per_update))
    top.set_xlabel("environment frames (thousands)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.axhline(99, color="0.5", lw=0.8, ls="--")
    ax.set(xlabel="PPO update", ylabel="deterministic success (%)", ylim=(-2, 102))
    ax.set_title("Periodic deterministic evaluations (eval_history.csv)", fontsize=10)
    ax.grid(alpha=0.3)
    save_figure(fig, path)
