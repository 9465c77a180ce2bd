#!/usr/bin/env python
"""Does the numpy twin of the step earn its place? Steps/s of ``gym.make("UAVWindow-v0")`` on the paper task as it
is (the numpy twin: ``dynamics``' numpy namespace) against the same adapter on the TorchRL row
(``backend="torch"``: ``UAVWindowEnv(num_envs=1)`` stepped by ``step_outputs``), eager and with
``compile_transition=True``, in one process.

    python tools/bench_gym.py                    # table, the ratio and the decision
    python tools/bench_gym.py --json             # one JSON object
    python tools/bench_gym.py --steps 5000 --rounds 3 --no-compile

Every adapter flies the same seeded episodes under the same random actions, in interleaved rounds (so all see
the same machine load), through ``gym.make``'s wrappers as a gymnasium user steps it; the figure is the median
round's steps/s. ``bare_row_compiled`` is no adapter but the compiled row's ``step_outputs`` alone: the
ceiling of any adapter over the TorchRL row (it bounds the ratio a better torch adapter could reach). The eager
torch row is checked to fly the numpy twin's episodes (the same rewards) in every round.
The rule (issue 37): keep the twin only if the torch row cannot come within 1.5x of it, i.e. if
numpy / torch > 1.5 for the fastest torch row.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import gymnasium as gym
import numpy as np
import torch

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)

THRESHOLD = 1.5  # the twin stays if the torch row is more than this many times slower
ADAPTERS = {
    "numpy": {},
    "torch": {"backend": "torch"},
    "torch_compiled": {"backend": "torch", "compile_transition": True},
    "bare_row_compiled": None,  # no adapter at all: the ceiling of any adapter over the TorchRL row
}


class BareRow:
    """``UAVWindowEnv(num_envs=1, compile_transition=True)``'s ``step_outputs`` and nothing else (no checks, no
    observation or info to build): what the fastest possible adapter over the TorchRL row would cost."""

    def __init__(self):
        from uav_snn_rl.envs import UAVWindowEnv

        self.env = UAVWindowEnv(num_envs=1, seed=0, validate_actions=False, compile_transition=True)

    def reset(self, seed=None):
        if seed is not None:
            self.env.set_seed(seed)
        return self.env.reset_all(), {}

    def step(self, a):
        out = self.env.step_outputs(torch.from_numpy(a).unsqueeze(0))
        return None, float(out["reward"]), bool(out["terminated"]), bool(out["truncated"]), None

    def close(self):
        pass


def _round(env, actions: np.ndarray, seed: int) -> tuple[float, float]:
    """``len(actions)`` steps from a seeded reset, resetting at every episode's end: (seconds, reward sum)."""
    env.reset(seed=seed)
    total, t0 = 0.0, time.perf_counter()
    for a in actions:
        _, r, term, trunc, _ = env.step(a)
        total += r
        if term or trunc:
            env.reset()
    return time.perf_counter() - t0, total


def bench(steps: int, rounds: int, compiled: bool = True) -> dict:
    """Median steps/s of each adapter with raw and normalised observations, and each torch row's ratio."""
    names = [n for n in ADAPTERS if compiled or "compiled" not in n]
    rng = np.random.default_rng(0)
    out = {}
    for norm in (False, True):
        tag = "_normalized" if norm else ""
        envs = {
            n: BareRow() if ADAPTERS[n] is None else gym.make("UAVWindow-v0", normalize_obs=norm, **ADAPTERS[n])
            for n in names
        }
        warm = rng.uniform(-0.7, 0.7, (300, 3)).astype(np.float32)
        for env in envs.values():  # warm-up (the compiled row's one-time compile happens here, excluded)
            _round(env, warm, 0)
        rates = {n: [] for n in names}
        for k in range(rounds):
            actions = (rng.normal(0, 0.5, (steps, 3)) + [0.4, 0, 0]).astype(np.float32)
            sums = {}
            for n, env in envs.items():
                seconds, sums[n] = _round(env, actions, seed=k)
                rates[n].append(steps / seconds)
            if sums["torch"] != sums["numpy"]:
                raise AssertionError(f"the torch row flew other episodes: reward {sums['torch']} != {sums['numpy']}")
        for n in names:
            out[f"{n}{tag}"] = statistics.median(rates[n])
        for n in names[1:]:
            out[f"ratio_numpy_to_{n}{tag}"] = out[f"numpy{tag}"] / out[f"{n}{tag}"]
        for env in envs.values():
            env.close()
    best = min(v for k, v in out.items() if k.startswith("ratio_") and "bare" not in k)  # adapters only
    out["best_ratio"] = best
    out["decision"] = "keep the numpy twin" if best > THRESHOLD else "delete the numpy twin"
    out["host"] = host()
    return out


def host() -> str:
    """bench_env.py's host line, with the torch threads this measurement used."""
    from bench_env import host as env_host  # tools/ is on the path of a tool run as a script

    return f"{env_host()}; {torch.get_num_threads()} torch threads"


def table(res: dict) -> str:
    lines = [
        "| adapter | raw obs steps/s | numpy / it | normalize_obs=True steps/s | numpy / it |",
        "|---|---:|---:|---:|---:|",
    ]
    for n in ADAPTERS:
        if n not in res:
            continue
        cells = []
        for tag in ("", "_normalized"):
            ratio = res.get(f"ratio_numpy_to_{n}{tag}")
            cells += [f"{res[n + tag]:,.0f}", "" if ratio is None else f"{ratio:.1f}x"]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"host: {res['host']}",
        f"fastest torch adapter: the numpy twin is {res['best_ratio']:.1f}x it (threshold {THRESHOLD}x): "
        f"{res['decision']}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000, help="steps per adapter per round (default 20000)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds; the median is reported (default 5)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1: one gymnasium env)")
    ap.add_argument("--no-compile", action="store_true", help="skip the compiled torch row (its compile takes a while)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.rounds < 1 or args.threads < 1:
        ap.error("--steps, --rounds and --threads must be >= 1")
    torch.set_num_threads(args.threads)
    res = bench(args.steps, args.rounds, compiled=not args.no_compile)
    sys.stdout.write((json.dumps(res, indent=2) if args.json else table(res)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
