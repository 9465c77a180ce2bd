#!/usr/bin/env python
"""Stable-Baselines3 PPO on ``UAVWindow-v0``: env steps and wall seconds to 95% deterministic success.

A client of the gymnasium adapter as any gymnasium user would write it: ``gym.make("UAVWindow-v0",
normalize_obs=True)`` in SB3's ``DummyVecEnv``, PPO's ``MlpPolicy``. Every ``--eval-every`` env steps the
deterministic policy (the mean action) flies ``--eval-episodes`` fixed-seed episodes; a seed's run stops at the
first evaluation with success >= ``--target``, or at ``--max-steps`` / ``--max-minutes``.

    python tools/sb3_ppo.py --seeds 0 1 2
    python tools/sb3_ppo.py --seeds 0 --max-minutes 15 --out sb3_result.json

Needs the optional extra: pip install "uav-snn-rl[sb3]" (or pip install stable-baselines3).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import EVENT_NAMES

INSTALL_HINT = 'stable-baselines3 is not installed: pip install "uav-snn-rl[sb3]"  (or: pip install stable-baselines3)'


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="one run per seed")
    ap.add_argument("--window-size", type=float, default=20.0, help="opening size (w = h) for training and eval")
    ap.add_argument("--target", type=float, default=0.95, help="deterministic success rate that ends a run")
    ap.add_argument("--eval-every", type=int, default=20_000, help="env steps between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=200, help="episodes per evaluation (fixed seeds)")
    ap.add_argument("--max-steps", type=int, default=1_000_000, help="env-step budget per seed")
    ap.add_argument("--max-minutes", type=float, default=15.0, help="wall-clock budget per seed")
    ap.add_argument("--n-envs", type=int, default=8, help="parallel envs in SB3's DummyVecEnv")
    ap.add_argument("--n-steps", type=int, default=256, help="PPO rollout length per env")
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    for name in ("eval_every", "eval_episodes", "max_steps", "n_envs", "n_steps", "batch_size", "threads"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not 0 < args.target <= 1:
        ap.error(f"--target must be in (0, 1], got {args.target}")
    if args.max_minutes <= 0 or args.lr <= 0:
        ap.error("--max-minutes and --lr must be > 0")
    return args


def make_env(window_size: float):
    return gym.make("UAVWindow-v0", window_size=window_size, normalize_obs=True)


def evaluate(model, window_size: float, episodes: int, seed: int = 10_000) -> dict:
    """Deterministic success rate over ``episodes`` fixed-seed episodes, flown side by side (batched predict)."""
    envs = [make_env(window_size) for _ in range(episodes)]
    obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
    active = np.ones(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    steps = np.zeros(episodes, dtype=np.int64)
    events: dict[str, int] = {}
    while active.any():
        actions, _ = model.predict(obs, deterministic=True)
        for i in np.flatnonzero(active):
            obs[i], _, term, trunc, info = envs[i].step(actions[i])
            steps[i] += 1
            if term or trunc:
                active[i] = False
                success[i] = info["success"]
                name = EVENT_NAMES[info["event"]]
                events[name] = events.get(name, 0) + 1
    return {"success_rate": float(success.mean()), "mean_steps": float(steps.mean()), "events": events}


def run_seed(seed: int, args: argparse.Namespace) -> dict:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(args.threads)
    vec = DummyVecEnv([lambda: make_env(args.window_size) for _ in range(args.n_envs)])
    vec.seed(seed)
    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    curve, reached = [], None
    t0, train_seconds = time.perf_counter(), 0.0
    while model.num_timesteps < args.max_steps and time.perf_counter() - t0 < 60 * args.max_minutes:
        t_train = time.perf_counter()
        model.learn(total_timesteps=args.eval_every, reset_num_timesteps=False)
        train_seconds += time.perf_counter() - t_train
        ev = evaluate(model, args.window_size, args.eval_episodes)
        point = {
            "env_steps": int(model.num_timesteps),
            "wall_seconds": round(time.perf_counter() - t0, 1),
            "train_seconds": round(train_seconds, 1),
            **ev,
        }
        curve.append(point)
        print(
            f"seed {seed}: {point['env_steps']:>8} env steps  {point['wall_seconds']:>7.1f} s  "
            f"success {ev['success_rate']:6.1%}  mean steps {ev['mean_steps']:5.1f}  {ev['events']}",
            flush=True,
        )
        if ev["success_rate"] >= args.target:
            reached = point
            break
    best = max(curve, key=lambda p: p["success_rate"]) if curve else None
    return {"seed": seed, "reached": reached, "best": best, "curve": curve}


def summary_line(result: dict, target: float) -> str:
    r, b = result["reached"], result["best"]
    if r is not None:
        return (
            f"seed {result['seed']}: {target:.0%} deterministic success after {r['env_steps']} env steps, "
            f"{r['wall_seconds']} s wall ({r['train_seconds']} s training)"
        )
    got = f"{b['success_rate']:.1%} at {b['env_steps']} env steps" if b else "no evaluation"
    return f"seed {result['seed']}: did not reach {target:.0%}; best {got}"


def main(argv=None) -> int:
    args = parse_args(argv)  # first: --help answers without the optional extra
    if importlib.util.find_spec("stable_baselines3") is None:
        print(INSTALL_HINT, file=sys.stderr)
        return 1
    results = [run_seed(seed, args) for seed in args.seeds]
    for res in results:
        print(summary_line(res, args.target))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {"args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}, "results": results},
                indent=1,
            )
        )
    return 0 if all(r["reached"] is not None for r in results) else 2


if __name__ == "__main__":
    sys.exit(main())
