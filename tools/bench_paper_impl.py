#!/usr/bin/env python
"""Training time per episode of the paper's own implementation beside our paper protocol, on this host.

    git clone https://github.com/noahwalugembe/3D-UAV_bridge_drone_project /tmp/paper_impl
    python tools/bench_paper_impl.py --paper-repo /tmp/paper_impl --episodes 50 --threads 1
    python tools/bench_paper_impl.py --paper-repo /tmp/paper_impl --episodes 50 --json

What it measures, in alternating blocks (``--blocks``, default 3: paper, ours; ours, paper; paper, ours),
each block a fresh subprocess of the same Python that runs one training from its start for ``--episodes``
episodes:

* the paper's implementation: a small driver imports ``snn_ac_algo`` from ``--paper-repo``, sets its
  ``MAX_EPISODE`` to the episode count and calls its ``main()`` (its training loop: one env, one PPO update
  of ``PPO_EPOCHS`` full-batch passes after every episode) in a temporary working directory, with
  matplotlib's Agg backend. Nothing of its code is copied here and none of its files is edited. With
  ``--paper-render off`` (default) the driver makes ``plt.pause`` and the canvas's ``draw_idle`` no-ops,
  so the live 3D plot it draws every third step is never rasterized (the per-episode axis set-up, which
  only creates artists, still runs): the time is its training alone. ``--paper-render agg`` leaves them,
  so every draw is rendered into the off-screen Agg canvas, which stands in for its on-screen figure.
  Its seconds per episode are timed between the lines it prints at the end of each episode's flight:
  (time of episode N's line - time of episode 1's line) / (N - 1), i.e. N - 1 whole cycles of PPO update
  plus the next flight, leaving out start-up (imports, model and optimizer set-up) and the first episode.
* our paper protocol (``experiment=paper``): ``tools/bench.py``'s ``paper_protocol(episodes)``, which
  also leaves out the first episode (it holds the one-time compile of the env transition).

Both get ``--threads`` torch threads (``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` in the environment and
``torch.set_num_threads``). The two fly different trajectories (each its own seed-7 run), so seconds per
env step are printed too: the paper's steps are those of the timed episodes 2..N, ours the mean over all
N episodes (``paper_protocol``'s ``paper_steps_per_episode``). The ratios are paper / ours, pooled over the
blocks (total seconds over total episodes, or steps); the per-block range is printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
REPO = TOOLS.parent
PAPER_URL = "https://github.com/noahwalugembe/3D-UAV_bridge_drone_project"

# Runs the paper's training loop from the checkout at argv[1]; prints one JSON line on stdout.
PAPER_DRIVER = r"""
import json, os, shutil, sys, tempfile, time
t_start = time.perf_counter()
path, episodes, threads, render = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
import torch
torch.set_num_threads(threads)
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.backend_bases import FigureCanvasBase
sys.path.insert(0, path)
import snn_ac_algo
snn_ac_algo.MAX_EPISODE = episodes
if render == "off":
    plt.pause = lambda *a, **k: None
    FigureCanvasBase.draw_idle = lambda self, *a, **k: None
marks = []
def _print(*args, **kwargs):
    if args and isinstance(args[0], str) and args[0].startswith("Episode "):
        marks.append((time.perf_counter(), int(args[0].split("Steps:")[1].split()[0])))
    print(*args, file=sys.stderr, **kwargs)
snn_ac_algo.print = _print
work = tempfile.mkdtemp(prefix="paper_impl_run_")
os.chdir(work)
try:
    snn_ac_algo.main()
finally:
    os.chdir("/")
    shutil.rmtree(work, ignore_errors=True)
(t1, _), (tn, _) = marks[0], marks[-1]
steps = [s for _, s in marks]
print(json.dumps({
    "episodes": len(marks),
    "s_per_episode": (tn - t1) / (len(marks) - 1),
    "steps_per_episode": sum(steps[1:]) / (len(steps) - 1),
    "s_per_step": (tn - t1) / sum(steps[1:]),
    "startup_s": t1 - t_start,
    "first_episode_steps": steps[0],
}))
"""

# Runs our paper protocol through tools/bench.py; prints one JSON line on stdout.
OURS_DRIVER = r"""
import json, sys, time
t_start = time.perf_counter()
tools, episodes, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
import torch
torch.set_num_threads(threads)
sys.path.insert(0, tools)
import bench
out = bench.paper_protocol(episodes)
out["process_s"] = time.perf_counter() - t_start
print(json.dumps(out))
"""


def run_driver(code: str, args: list[str], threads: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], cwd=REPO, env=env, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        sys.exit(f"error: a benchmark subprocess failed (exit {proc.returncode}):\n{tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def paper_block(paper_repo: Path, episodes: int, threads: int, render: str) -> dict:
    return run_driver(PAPER_DRIVER, [str(paper_repo), str(episodes), str(threads), render], threads)


def ours_block(episodes: int, threads: int) -> dict:
    out = run_driver(OURS_DRIVER, [str(TOOLS), str(episodes), str(threads)], threads)
    return {
        "s_per_episode": out["paper_s_per_episode"],
        "steps_per_episode": out["paper_steps_per_episode"],
        "s_per_step": out["paper_s_per_episode"] / out["paper_steps_per_episode"],
        "first_episode_s": out["paper_first_episode_s"],
        "process_s": out["process_s"],
    }


def pooled(blocks: list[dict], episodes: int) -> tuple[float, float]:
    """(seconds per episode, seconds per step) over all blocks' timed episodes (each block: episodes - 1)."""
    seconds = sum(b["s_per_episode"] for b in blocks) * (episodes - 1)
    steps = sum(b["steps_per_episode"] for b in blocks) * (episodes - 1)
    return seconds / (len(blocks) * (episodes - 1)), seconds / steps


def measure(paper_repo: Path, episodes: int, threads: int, n_blocks: int, render: str, log) -> dict:
    paper, ours = [], []
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    for b in range(n_blocks):
        order = ("paper", "ours") if b % 2 == 0 else ("ours", "paper")
        for which in order:
            if which == "paper":
                paper.append(paper_block(paper_repo, episodes, threads, render))
                r = paper[-1]
            else:
                ours.append(ours_block(episodes, threads))
                r = ours[-1]
            log(
                f"block {b + 1}/{n_blocks} {which:<5}: {r['s_per_episode']:.4f} s/episode, "
                f"{r['steps_per_episode']:.1f} steps/episode, {1e3 * r['s_per_step']:.3f} ms/step"
            )
    p_ep, p_step = pooled(paper, episodes)
    o_ep, o_step = pooled(ours, episodes)
    block_ratios = [p["s_per_episode"] / o["s_per_episode"] for p, o in zip(paper, ours, strict=True)]
    block_step_ratios = [p["s_per_step"] / o["s_per_step"] for p, o in zip(paper, ours, strict=True)]
    return {
        "episodes": episodes,
        "blocks": n_blocks,
        "threads": threads,
        "paper_render": render,
        "paper_impl_s_per_episode": p_ep,
        "paper_impl_steps_per_episode": sum(p["steps_per_episode"] for p in paper) / n_blocks,
        "paper_impl_s_per_step": p_step,
        "paper_impl_startup_s": sum(p["startup_s"] for p in paper) / n_blocks,
        "ours_s_per_episode": o_ep,
        "ours_steps_per_episode": sum(o["steps_per_episode"] for o in ours) / n_blocks,
        "ours_s_per_step": o_step,
        "ours_first_episode_s": sum(o["first_episode_s"] for o in ours) / n_blocks,
        "ratio_per_episode": p_ep / o_ep,
        "ratio_per_step": p_step / o_step,
        "ratio_per_episode_block_min": min(block_ratios),
        "ratio_per_episode_block_max": max(block_ratios),
        "ratio_per_step_block_min": min(block_step_ratios),
        "ratio_per_step_block_max": max(block_step_ratios),
        "loadavg_1min_before": load_before,
        "loadavg_1min_after": os.getloadavg()[0],
        "wall_s": time.perf_counter() - t0,
        "paper_impl_blocks": paper,
        "ours_blocks": ours,
    }


def print_table(out: dict) -> None:
    print(
        f"\n{out['episodes']} episodes x {out['blocks']} blocks each, {out['threads']} thread(s), "
        f"paper render {out['paper_render']}, {out['wall_s']:.0f} s wall, "
        f"load average {out['loadavg_1min_before']:.2f} -> {out['loadavg_1min_after']:.2f}"
    )
    print(f"{'':<28}{'s/episode':>12}{'steps/episode':>15}{'ms/step':>10}{'excluded start-up':>20}")
    print(
        f"{'paper implementation':<28}{out['paper_impl_s_per_episode']:>12.4f}"
        f"{out['paper_impl_steps_per_episode']:>15.1f}{1e3 * out['paper_impl_s_per_step']:>10.3f}"
        f"{out['paper_impl_startup_s']:>13.1f} s + ep 1"
    )
    print(
        f"{'ours (experiment=paper)':<28}{out['ours_s_per_episode']:>12.4f}"
        f"{out['ours_steps_per_episode']:>15.1f}{1e3 * out['ours_s_per_step']:>10.3f}"
        f"{out['ours_first_episode_s']:>14.1f} s ep 1"
    )
    print(
        f"ratio paper/ours per episode: {out['ratio_per_episode']:.1f}x "
        f"(blocks {out['ratio_per_episode_block_min']:.1f}-{out['ratio_per_episode_block_max']:.1f}x)"
    )
    print(
        f"ratio paper/ours per step:    {out['ratio_per_step']:.1f}x "
        f"(blocks {out['ratio_per_step_block_min']:.1f}-{out['ratio_per_step_block_max']:.1f}x)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--paper-repo", required=True, type=Path, help="checkout of the paper's repository")
    ap.add_argument("--episodes", type=int, default=50, help="episodes per run (>= 2; the first is left out)")
    ap.add_argument("--blocks", type=int, default=3, help="runs of each, alternating")
    ap.add_argument("--threads", type=int, default=1, help="torch threads in both")
    ap.add_argument(
        "--paper-render",
        choices=("off", "agg"),
        default="off",
        help="off: the paper's live plot is never rasterized; agg: rendered off-screen",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if not (args.paper_repo / "snn_ac_algo.py").is_file():
        print(f"error: --paper-repo {args.paper_repo}: no snn_ac_algo.py there (clone {PAPER_URL})", file=sys.stderr)
        sys.exit(2)
    if args.episodes < 2 or args.blocks < 1 or args.threads < 1:
        print("error: --episodes must be >= 2, --blocks and --threads >= 1", file=sys.stderr)
        sys.exit(2)
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if args.json else (lambda s: print(s, flush=True))
    out = measure(args.paper_repo.resolve(), args.episodes, args.threads, args.blocks, args.paper_render, log)
    if args.json:
        print(json.dumps(out))
    else:
        print_table(out)


if __name__ == "__main__":
    main()
