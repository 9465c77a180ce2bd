#!/usr/bin/env python
"""Where one training iteration's time goes: collection and the PPO update timed apart, then the update under
``torch.profiler`` (the ops by self time, with their input shapes).

    python tools/profile_update.py --preset fast     # one fast-preset batch (16,384 frames) and its update
    python tools/profile_update.py --preset paper    # paper protocol: one episode and its 10-pass update
    python tools/profile_update.py --preset paper --threads 2 --rows 30

The update is timed on a copy of one collected batch (the fastest of ``--repeats``), so collection and update
are measured on the same data; the paper preset collects a few episodes first and profiles the update of the
last one.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402

from uav_snn_rl.runtime import tune_malloc  # noqa: E402
from uav_snn_rl.training.trainer import Trainer  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=("fast", "paper"), default="fast")
    ap.add_argument("--model", choices=("snn", "ann"), default="snn")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5, help="timed updates (the fastest is printed)")
    ap.add_argument("--rows", type=int, default=25, help="rows of the profiler table")
    args = ap.parse_args()
    tune_malloc()
    torch.set_num_threads(args.threads)
    budget = "train.max_frames=16384" if args.preset == "fast" else "train.episodes=50"
    cfg = bench.compose_config([f"experiment={args.preset}", f"model={args.model}", budget, "train.eval_every=0"])
    with tempfile.TemporaryDirectory() as d:
        trainer = Trainer(cfg, d)
        collector = trainer.make_collector()
        for _ in range(1 if args.preset == "fast" else 3):  # the paper preset: past the first (compiling) episode
            collector.collect_one()
        t0 = time.perf_counter()
        batch = collector.collect_one()
        t_collect = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats + 1):  # the first is a warm-up
            copy = batch.clone()
            t0 = time.perf_counter()
            trainer.update(copy)
            times.append(time.perf_counter() - t0)
        with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            trainer.update(batch.clone())
    a = cfg.algorithm
    mb = a.minibatch_size if 0 < a.minibatch_size < batch.numel() else batch.numel()
    passes = a.epochs * (batch.numel() // mb)
    best = min(times[1:])
    print(f"{args.preset} preset, {args.model}, {torch.get_num_threads()} thread(s), {batch.numel()} frames")
    print(f"collection {t_collect * 1e3:.1f} ms ({t_collect / batch.numel() * 1e6:.1f} us per frame)")
    print(f"update {best * 1e3:.1f} ms: {passes} passes of {mb} rows, {best / passes * 1e3:.2f} ms per pass")
    table = prof.key_averages(group_by_input_shape=True).table(
        sort_by="self_cpu_time_total", row_limit=args.rows, max_name_column_width=44, max_shapes_column_width=60
    )
    print(table)


if __name__ == "__main__":
    main()
