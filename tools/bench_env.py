#!/usr/bin/env python
"""Environment throughput: transitions per second of the transformed TorchRL env and of the gym adapter.

Random raw actions go through the transforms (normalised observation, 0.7*tanh action scaling) with
automatic partial resets, as a collector drives the env.

    python tools/bench_env.py                 # table
    python tools/bench_env.py --json          # one JSON object
    python tools/bench_env.py --sizes 1 8192 --seconds 3
    python tools/bench_env.py --compile       # also with the compiled transition and observation transform
    python tools/bench_env.py --floor         # also TorchRL's own cost: a do-nothing env with the same specs
    python tools/bench_env.py --gym-only      # only the gym adapter beside the plain-numpy yardstick
    python tools/bench_env.py --tasks paper full --sizes 1024 8192   # task-family levels beside the paper task
    python tools/bench_env.py --tasks paper full --compile           # ... also compiled against compiled
    python tools/bench_env.py --body quadrotor --sizes 8192 --compile  # the quadrotor beside the point mass

The gym adapter (``UAVWindow-v0``) is measured beside a plain numpy implementation of the same task written
here (:class:`NumpyWindowTask`, the yardstick; checked to give the same episodes first), in interleaved
rounds of the same random actions so both see the same machine load; the ratio is adapter / yardstick.

``--floor`` replaces the env's work by handing back stored outputs (same keys, shapes and transforms, the same
share of rows ending each step), so its rate is the ceiling any env with these specs reaches through
``step_and_maybe_reset`` on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import EVENT_NAMES, make_env
from uav_snn_rl.envs.dynamics import TaskParams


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
        done[phase[0] % 54 :: 54] = True
        phase[0] += 1
        out = step_out.clone(False)
        out.update({"done": done, "terminated": done, "truncated": torch.zeros_like(done)})
        return out

    base._step = _step
    base._reset = lambda td=None, **kw: reset_out.clone(False)
    return env


def bench_torchrl(
    num_envs: int, seconds: float, compiled: bool = False, null: bool = False, task=None, body: str = "point_mass"
) -> float:
    if null:
        env = _null_env(num_envs)
    else:
        env = make_env(num_envs=num_envs, seed=0, compile_transition=compiled, task=task, body=body)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    dim = env.action_spec.shape[-1]

    def step(td):
        td["action"] = torch.randn(num_envs, dim, generator=gen)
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


class NumpyWindowTask(gym.Env):
    """The yardstick: the same task written directly in plain numpy (float32 vectors, python-float rewards),
    as one would write a gymnasium env by hand; the same observation, reward, termination and info."""

    def __init__(self, window_size: float = 20.0, normalize_obs: bool = False, params: TaskParams | None = None):
        self.p = p = params or TaskParams()
        self.half = float(window_size) / 2
        self.window_size = float(window_size)
        self.normalize_obs = normalize_obs
        self.rng = np.random.default_rng(0)
        self.observation_space = gym.spaces.Box(-5.0, 5.0, shape=(6,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-p.action_bound, p.action_bound, shape=(3,), dtype=np.float32)
        self._scale = np.array([p.box] * 3 + [p.v_max] * 3, dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        p, n = self.p, self.rng.standard_normal(5)
        start = (options or {}).get("state")
        if start is None:
            start = [
                max(0.0, p.entry_x - p.start_offset),
                np.clip(p.window_center_y + p.start_pos_std * n[0], 0, p.box),
                np.clip(p.window_center_z + p.start_pos_std * n[1], 0, p.box),
                *(p.start_vel_std * n[2:]),
            ]
        start = np.asarray(start, dtype=np.float32)
        self.pos, self.vel = start[:3].copy(), start[3:].copy()
        self.target = self.passed = self.steps = 0
        return self._obs(), {"passed_windows": 0, "event": None, "window_size": self.window_size, "steps": 0}

    def _obs(self) -> np.ndarray:
        raw = np.concatenate([self.pos, self.vel])
        if not self.normalize_obs:
            return raw
        p = self.p
        xt = p.planes[min(self.target, 2)]
        obs = (raw - np.array([xt, p.window_center_y, p.window_center_z, 0, 0, 0], dtype=np.float32)) / self._scale
        obs[0] = -obs[0]
        return np.clip(np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0), -5.0, 5.0)

    def step(self, action):
        p = self.p
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"bad action {action!r}")
        self.steps += 1
        x_prev = float(self.pos[0])
        self.vel = np.clip(self.vel + np.clip(a, -p.action_bound, p.action_bound) * p.dt, -p.v_max, p.v_max)
        pos = self.pos + self.vel * p.dt
        oob = bool((pos < 0).any() or (pos > p.box).any())
        self.pos = np.clip(pos, 0.0, p.box)
        x, y, z = self.pos.tolist()
        _, vy, vz = self.vel.tolist()
        dy, dz, lateral = abs(y - p.window_center_y), abs(z - p.window_center_z), abs(vy) + abs(vz)
        inside = dy <= self.half and dz <= self.half
        r, terminated, event, passed_now = -p.step_penalty, False, None, False
        if oob:
            r, terminated, event = r - p.out_of_bounds_penalty, True, "out_of_bounds"
        else:
            r -= p.centering_coeff * (dy + dz) + p.lateral_coeff * lateral
            if x_prev < p.planes[self.target] <= x:
                if inside:
                    r += p.window_rewards[self.target]
                    self.passed += 1
                    self.target += 1
                    passed_now, event = True, "passed_window"
                    if self.passed == 3:
                        r, terminated, event = r + p.success_reward, True, "success"
                else:
                    r, terminated, event = r - p.missed_window_penalty, True, "missed_window"
        truncated = not terminated and self.steps >= p.max_steps
        if truncated and not passed_now:
            r, event = r - p.timeout_penalty, "timeout"
        xt = p.planes[min(self.target, 2)]
        r += float(np.clip(p.progress_coeff * (abs(xt - x_prev) - abs(xt - x)), -p.progress_clip, p.progress_clip))
        r += float(np.clip(p.align_max - p.align_coeff * (dy + dz) / self.half, -p.align_max, p.align_max))
        r -= p.stability_coeff * lateral
        r += p.corridor_bonus if abs(x - xt) <= p.corridor_reach and inside else 0.0
        info = {"passed_windows": self.passed, "event": event, "window_size": self.window_size, "steps": self.steps}
        if terminated or truncated:
            info["success"] = event == "success"
        return self._obs(), r, terminated, truncated, info


def check_same_task(episodes: int = 20) -> None:
    """The yardstick and the adapter fly the same episodes (same starts and actions): same events and step counts,
    rewards within float32 rounding. Raises AssertionError otherwise."""
    rng = np.random.default_rng(1)
    for ep in range(episodes):
        envs = [gym.make("UAVWindow-v0", normalize_obs=True).unwrapped, NumpyWindowTask(normalize_obs=True)]
        start = [30.0, 50 + rng.normal(0, 6), 50 + rng.normal(0, 6), *rng.normal(0, 0.1, 3)]
        obs = [e.reset(options={"state": start})[0] for e in envs]
        for _ in range(230):
            a = np.clip(rng.normal([0.5, 0, 0], 0.4), -0.7, 0.7).astype(np.float32)
            out = [e.step(a) for e in envs]
            obs = [o[0] for o in out]
            assert np.allclose(obs[0], obs[1], atol=1e-6), (ep, obs)
            assert abs(out[0][1] - out[1][1]) < 1e-3 and out[0][2:4] == out[1][2:4], (ep, out)
            assert _plain_info(out[0][4], out[1][4]) == out[1][4], (ep, out[0][4], out[1][4])
            if out[0][2] or out[0][3]:
                break


def _plain_info(info: dict, keys) -> dict:
    """The adapter's info in the yardstick's plain form: the yardstick's ``keys`` (the adapter adds the raw state
    and ``success`` on every step), Python numbers, the event by name (None for none)."""
    plain = {k: v.item() if isinstance(v, np.generic) else v for k, v in info.items() if k in keys}
    plain["event"] = None if plain["event"] == 0 else EVENT_NAMES[plain["event"]]
    return plain


def _rollout(env, actions: np.ndarray) -> int:
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions)


def bench_gym_vs_numpy(seconds: float, round_steps: int = 2000) -> dict:
    """Steps/s of the adapter (through ``gym.make``'s wrappers and bare) and of the yardstick, raw and normalised
    observations: interleaved rounds of the same actions, the median round of each."""
    check_same_task()
    acts = np.random.default_rng(0).uniform(-0.7, 0.7, (round_steps, 3)).astype(np.float32)
    out = {}
    for norm in (False, True):
        tag = "_normalized" if norm else ""
        envs = {
            f"gym_adapter{tag}": gym.make("UAVWindow-v0", normalize_obs=norm),
            f"gym_adapter_unwrapped{tag}": gym.make("UAVWindow-v0", normalize_obs=norm).unwrapped,
            f"numpy_yardstick{tag}": NumpyWindowTask(normalize_obs=norm),
        }
        rates = {k: [] for k in envs}
        for env in envs.values():
            env.reset(seed=0)
            _rollout(env, acts[:200])  # warm-up
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end or not rates[next(iter(rates))]:
            for name, env in envs.items():
                t0 = time.perf_counter()
                n = _rollout(env, acts)
                rates[name].append(n / (time.perf_counter() - t0))
        out.update({k: statistics.median(v) for k, v in rates.items()})
        ratio = out[f"gym_adapter_unwrapped{tag}"] / out[f"numpy_yardstick{tag}"]
        out[f"ratio_adapter_unwrapped_to_numpy{tag}"] = ratio
    return out


def host() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = " ".join(f"{v:.1f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    return (
        f"{cpu}, {os.cpu_count()} cores, load avg {load}; python {platform.python_version()}, "
        f"numpy {np.__version__}, torch {torch.__version__}, gymnasium {gym.__version__}"
    )


def bench_tasks(tasks: list[str], sizes: list[int], seconds: float, rounds: int = 3, compiled: bool = False) -> dict:
    """Each level's throughput, measured in interleaved rounds (the median of ``rounds``) so all see the same
    machine load, and each level's ratio to the paper task's at the same batch size (eager against eager, or
    with ``compiled`` compiled against compiled)."""
    out, tag = {}, "_compiled" if compiled else ""
    for n in sizes:
        rates = {t: [] for t in tasks}
        for _ in range(rounds):
            for t in tasks:
                rates[t].append(bench_torchrl(n, seconds / rounds, compiled=compiled, task=t))
        for t in tasks:
            out[f"task_{t}_num_envs_{n}{tag}"] = statistics.median(rates[t])
        paper = out.get(f"task_paper_num_envs_{n}{tag}")
        for t in tasks:
            if paper and t != "paper":
                out[f"ratio_{t}_to_paper_num_envs_{n}{tag}"] = out[f"task_{t}_num_envs_{n}{tag}"] / paper
    return out


def bench_bodies(task: str, sizes: list[int], seconds: float, rounds: int = 3, compiled: bool = False) -> dict:
    """The quadrotor's control steps per second beside the point mass's on the same track, in interleaved
    rounds (the median of ``rounds``), and their ratio; the report names the quadrotor's sub-steps per step."""
    from uav_snn_rl.envs.quadrotor import QUADROTOR

    out, tag = {"quadrotor_substeps_per_control_step": QUADROTOR.p.substeps}, "_compiled" if compiled else ""
    bodies = ("point_mass", "quadrotor")
    for n in sizes:
        rates = {b: [] for b in bodies}
        for _ in range(rounds):
            for b in bodies:
                rates[b].append(bench_torchrl(n, seconds / rounds, compiled=compiled, task=task, body=b))
        for b in bodies:
            out[f"body_{b}_{task}_num_envs_{n}{tag}"] = statistics.median(rates[b])
        ratio = out[f"body_quadrotor_{task}_num_envs_{n}{tag}"] / out[f"body_point_mass_{task}_num_envs_{n}{tag}"]
        out[f"ratio_quadrotor_to_point_mass_{task}_num_envs_{n}{tag}"] = ratio
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 8192], help="num_envs to measure")
    ap.add_argument("--seconds", type=float, default=2.0, help="measuring time per configuration")
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--compile", action="store_true", help="also measure the compiled transition")
    ap.add_argument("--floor", action="store_true", help="also measure a do-nothing env with the same specs")
    ap.add_argument("--gym-only", action="store_true", help="only the gym adapter and the numpy yardstick")
    ap.add_argument("--tasks", nargs="+", help="only these levels of the task family (conf/task/), interleaved")
    ap.add_argument("--body", choices=["quadrotor"], help="the quadrotor beside the point mass (on --tasks' first)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    results = {}
    if args.body:
        task = args.tasks[0] if args.tasks else "paper"
        results = {} if args.compile else bench_bodies(task, args.sizes, args.seconds * 3)
        if args.compile:  # the one-time compiles happen in each env's warm-up steps, excluded
            results.update(bench_bodies(task, args.sizes, args.seconds * 3, compiled=True))
        _print(results, args.json)
        return
    if args.tasks:
        results = bench_tasks(args.tasks, args.sizes, args.seconds * 3)
        if args.compile:  # the one-time compiles happen in each env's warm-up steps, excluded
            results.update(bench_tasks(args.tasks, args.sizes, args.seconds * 3, compiled=True))
        _print(results, args.json)
        return
    if not args.gym_only:
        results.update({f"torchrl_num_envs_{n}": bench_torchrl(n, args.seconds) for n in args.sizes})
    if args.compile and not args.gym_only:  # the first steps (warm-up) hold the one-time compile, excluded
        results.update({f"torchrl_num_envs_{n}_compiled": bench_torchrl(n, args.seconds, True) for n in args.sizes})
    if args.floor and not args.gym_only:
        results.update({f"torchrl_num_envs_{n}_floor": bench_torchrl(n, args.seconds, null=True) for n in args.sizes})
    results.update(bench_gym_vs_numpy(args.seconds))
    _print(results, args.json)


def _print(results: dict, as_json: bool) -> None:
    if as_json:
        print(
            json.dumps(
                {"host": host(), **{k: round(v, 2) if k.startswith("ratio") else round(v) for k, v in results.items()}}
            )
        )
        return
    print(f"host: {host()}")
    print(f"{'configuration':<52}{'transitions/s':>16}")
    for k, v in results.items():
        print(f"{k:<52}{v:>16.2f}" if k.startswith("ratio") else f"{k:<52}{v:>16,.0f}")


if __name__ == "__main__":
    main()
