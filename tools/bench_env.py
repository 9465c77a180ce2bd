#!/usr/bin/env python
"""Environment throughput: transitions per second of the transformed TorchRL env and of the gym adapter.

Random raw actions go through the transforms (normalised observation, 0.7*tanh action scaling) with
automatic partial resets, as a collector drives the env.

    python tools/bench_env.py                 # table
    python tools/bench_env.py --json          # one JSON object
    python tools/bench_env.py --sizes 1 8192 --seconds 3
    python tools/bench_env.py --compile       # also with the compiled transition, reset and observation transform
    python tools/bench_env.py --floor         # also TorchRL's own cost: a do-nothing env with the same specs

``--floor`` replaces the env's work by handing back stored outputs (same keys, shapes and transforms, the same
share of rows ending each step), so its rate is the ceiling any env with these specs reaches through
``step_and_maybe_reset`` on this machine.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from tensordict import TensorDict

from uav_snn_rl.envs import make_env


def _null_env(num_envs: int):
    """The transformed env with its base's ``_step``/``_reset`` replaced by stored outputs of real ones.

    1 row in 54 (the episode length of a random policy, about) is done on each step, so partial resets run as
    often as in the real env. The observation transform is the compiled one, its cheapest form."""
    env = make_env(num_envs=num_envs, seed=0, compile_transition=True)
    base = env.base_env
    reset_out = base._reset(None)
    step_out = base._step(TensorDict({"action": torch.zeros(num_envs, 3)}, batch_size=[num_envs]))
    phase = [0]

    def _step(td):
        done = torch.zeros(num_envs, 1, dtype=torch.bool)
        done[phase[0] % 54::54] = True
        phase[0] += 1
        out = step_out.clone(False)
        out.update({"done": done, "terminated": done, "truncated": torch.zeros_like(done)})
        return out

    base._step = _step
    base._reset = lambda td=None, **kw: reset_out.clone(False)
    return env


def bench_torchrl(num_envs: int, seconds: float, compiled: bool = False, null: bool = False) -> float:
    env = _null_env(num_envs) if null else make_env(num_envs=num_envs, seed=0, compile_transition=compiled)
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
    ap.add_argument("--floor", action="store_true", help="also measure a do-nothing env with the same specs")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    results = {f"torchrl_num_envs_{n}": bench_torchrl(n, args.seconds) for n in args.sizes}
    if args.compile:  # the first steps (warm-up) hold the one-time compile, excluded from the rate
        results.update({f"torchrl_num_envs_{n}_compiled": bench_torchrl(n, args.seconds, True) for n in args.sizes})
    if args.floor:
        results.update({f"torchrl_num_envs_{n}_floor": bench_torchrl(n, args.seconds, null=True) for n in args.sizes})
    results["gym_adapter"] = bench_gym(args.seconds)
    if args.json:
        print(json.dumps({k: round(v) for k, v in results.items()}))
        return
    print(f"{'configuration':<28}{'transitions/s':>16}")
    for k, v in results.items():
        print(f"{k:<28}{v:>16,.0f}")


if __name__ == "__main__":
    main()
