#!/usr/bin/env python
"""Environment throughput: transitions per second of the transformed TorchRL env and of the gym adapter.

Random raw actions go through the transforms (normalised observation, 0.7*tanh action scaling) with
automatic partial resets, as a collector drives the env.

    python tools/bench_env.py                 # table
    python tools/bench_env.py --json          # one JSON object
    python tools/bench_env.py --sizes 1 8192 --seconds 3
    python tools/bench_env.py --compile       # also with the compiled transition and reset (compile time shown)
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import make_env


def bench_torchrl(num_envs: int, seconds: float, compiled: bool = False) -> float:
    env = make_env(num_envs=num_envs, seed=0, compile_transition=compiled)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)

    def step(td):
        td["action"] = torch.randn(num_envs, 3, generator=gen)
        _, td = env.step_and_maybe_reset(td)
        return td

    for _ in range(10):
        td = step(td)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            td = step(td)
        steps += 10
    return steps * num_envs / (time.perf_counter() - t0)


def bench_gym(seconds: float) -> float:
    env = gym.make("UAVWindow-v0")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(rng.uniform(-0.7, 0.7, 3).astype(np.float32))
        steps += 1
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 8192], help="num_envs to measure")
    ap.add_argument("--seconds", type=float, default=2.0, help="measuring time per configuration")
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--compile", action="store_true", help="also measure the compiled transition and reset")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    results = {f"torchrl_num_envs_{n}": bench_torchrl(n, args.seconds) for n in args.sizes}
    if args.compile:  # the first steps (warm-up) hold the one-time compile, excluded from the rate
        results.update({f"torchrl_num_envs_{n}_compiled": bench_torchrl(n, args.seconds, True) for n in args.sizes})
    results["gym_adapter"] = bench_gym(args.seconds)
    if args.json:
        print(json.dumps({k: round(v) for k, v in results.items()}))
        return
    print(f"{'configuration':<28}{'transitions/s':>16}")
    for k, v in results.items():
        print(f"{k:<28}{v:>16,.0f}")


if __name__ == "__main__":
    main()
