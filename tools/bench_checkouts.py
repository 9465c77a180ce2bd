#!/usr/bin/env python
"""The SNN's training speed and roofline fraction in two checkouts of this project, alternately, same host.

    git worktree add ../before <commit>
    python tools/bench_checkouts.py ../before . [--rounds 2] [--threads 1] [--json]

Each round runs, in each checkout in turn (a fresh subprocess with that checkout's package first on
``sys.path``), this checkout's ``tools/bench.py`` measurements, so only the code measured differs: the host's
matmul rate at the SNN's shapes (before and after, averaged), fast-preset training frames/s of the SNN and the
ANN over 65,536 frames, and one PPO update of each on one collected batch of 16,384 frames (the fastest of 3).
It prints per run the roofline fraction of the training loop and of the update alone and the SNN/ANN time per
update, so a speed change is measured against the code before it on the same host in the same session
(hosts differ 3-4x from day to day).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parent

# Runs with the measured checkout's package first on sys.path and THIS checkout's tools/bench.py (argv[2]), so
# both checkouts are timed by the same measuring code; prints one JSON line.
DRIVER = r"""
import json, sys
import torch
sys.path.insert(0, sys.argv[2])
import bench
from uav_snn_rl.runtime import tune_malloc
tune_malloc()
torch.set_num_threads(int(sys.argv[1]))
out = {"matmul_before": bench.matmul_flops_per_s(2.0)}
out["snn_frames_per_s"] = bench.train_frames_per_second("snn", 65536)
out["ann_frames_per_s"] = bench.train_frames_per_second("ann", 65536)
out["snn_update_s"] = bench.update_seconds("snn")["snn_update_s"]
out["ann_update_s"] = bench.update_seconds("ann")["ann_update_s"]
out["matmul_after"] = bench.matmul_flops_per_s(2.0)
peak, flops = (out["matmul_before"] + out["matmul_after"]) / 2, bench.snn_update_flops_per_frame()
out["host_matmul_gflops"] = peak / 1e9
out["train_roofline_fraction"] = out["snn_frames_per_s"] * flops / peak
out["update_roofline_fraction"] = 16384 * flops / out["snn_update_s"] / peak
out["snn_ann_update_time_ratio"] = out["snn_update_s"] / out["ann_update_s"]
print(json.dumps(out))
"""


def run(checkout: Path, threads: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout), OMP_NUM_THREADS=str(threads))
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER, str(threads), str(TOOLS)],
        cwd=checkout,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-10:])
        sys.exit(f"error: the measurement in {checkout} failed (exit {proc.returncode}):\n{tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkouts", nargs=2, type=Path, help="two checkouts of this repository (e.g. before and after)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds, each running both checkouts in turn")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    for c in args.checkouts:
        if not (c / "tools" / "bench.py").is_file() or not (c / "uav_snn_rl").is_dir():
            print(f"error: {c}: not a checkout of this repository (no tools/bench.py, uav_snn_rl/)", file=sys.stderr)
            sys.exit(2)
    if args.rounds < 1 or args.threads < 1:
        print("error: --rounds and --threads must be >= 1", file=sys.stderr)
        sys.exit(2)
    results: dict[str, list[dict]] = {str(c): [] for c in args.checkouts}
    keys = ("host_matmul_gflops", "snn_frames_per_s", "train_roofline_fraction", "snn_update_s")
    keys += ("update_roofline_fraction", "snn_ann_update_time_ratio")
    for r in range(args.rounds):
        for c in args.checkouts:
            out = run(c.resolve(), args.threads)
            results[str(c)].append(out)
            if not args.json:
                print(f"round {r + 1} {c}: " + ", ".join(f"{k} {out[k]:.3f}" for k in keys), flush=True)
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()
