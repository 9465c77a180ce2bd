"""Evaluate a policy on many episodes at once in one batched env; task, spike and energy metrics.

Each row of the batched env flies one episode; rows that have ended are ignored until the last one ends.
"""

from __future__ import annotations

from collections import Counter

import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

from uav_snn_rl.envs import make_env
from uav_snn_rl.envs.dynamics import ENDING_EVENTS, EVENT_NAMES, TaskParams
from uav_snn_rl.evaluation.baselines import PDController, RandomController, time_optimal_steps
from uav_snn_rl.evaluation.spikes import SpikeRecorder, energy_per_decision
from uav_snn_rl.models import SpikingBody, network_body
from uav_snn_rl.reporting.stats import wilson_interval

POLICIES = ("learned", "pd", "random")


def evaluate(policy: str, params: TaskParams, episodes: int = 1000, window_size: float = 20.0, seed: int = 0,
             actor=None, deterministic: bool = True, trajectories: int = 20) -> dict:
    """Run ``episodes`` episodes of ``policy`` ("learned" needs ``actor``) and return the metrics dict."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    env = make_env(num_envs=episodes, window_size=window_size, seed=seed, params=params)
    body = None
    if policy == "learned":
        if actor is None:
            raise ValueError("policy=learned needs an actor (a checkpoint)")
        body = network_body(actor)
        act_kind = InteractionType.DETERMINISTIC if deterministic else InteractionType.RANDOM

        def act(td):
            with set_interaction_type(act_kind):
                return actor(td)
    else:
        controller = PDController(params) if policy == "pd" else RandomController(params, seed)

        def act(td):
            # baselines give env-scale accelerations; the env transform expects raw u with a = b*tanh(u)
            a = controller(td["state"]) / params.action_bound
            td["action"] = torch.atanh(a.clamp(-1 + 1e-6, 1 - 1e-6))
            return td

    recorder = None
    if isinstance(body, SpikingBody):
        body.record_trains = True
        recorder = SpikeRecorder(body.num_hidden_neurons, body.num_steps)
    n_traj = min(trajectories, episodes)
    active = torch.ones(episodes, dtype=torch.bool)
    result = {k: torch.zeros(episodes) for k in ("reward", "steps", "windows", "success")}
    event = torch.zeros(episodes, dtype=torch.long)
    td = env.reset()
    paths = [[p] for p in td["state"][:n_traj, :3].tolist()]
    try:
        with torch.no_grad():
            for _ in range(params.max_steps):
                td = act(td)
                if recorder is not None:
                    recorder.add(body.last_trains, active)
                td = env.step(td)
                nxt = td["next"]
                done = nxt["done"].squeeze(-1)
                for i in range(n_traj):
                    if active[i]:
                        paths[i].append(nxt["state"][i, :3].tolist())
                ended = done & active
                if bool(ended.any()):
                    result["reward"][ended] = nxt["episode_reward"].squeeze(-1)[ended]
                    result["steps"][ended] = nxt["step_count"].squeeze(-1)[ended].float()
                    result["windows"][ended] = nxt["passed_windows"].squeeze(-1)[ended].float()
                    result["success"][ended] = nxt["success"].squeeze(-1)[ended].float()
                    event[ended] = nxt["event"].squeeze(-1)[ended]
                active &= ~done
                if not bool(active.any()):
                    break
                td = step_mdp(td)
    finally:
        if body is not None:
            body.record_trains = False
    succ = result["success"].bool()
    n_succ = int(succ.sum())
    counts = Counter(EVENT_NAMES[int(e)] for e in event)
    out = {
        "policy": policy,
        "deterministic": bool(deterministic) if policy == "learned" else None,
        "episodes": episodes,
        "window_size": window_size,
        "seed": seed,
        "success_rate": n_succ / episodes,
        "success_ci95": list(wilson_interval(n_succ, episodes)),
        "mean_reward": float(result["reward"].mean()),
        "mean_steps": float(result["steps"].mean()),
        "mean_steps_success": float(result["steps"][succ].mean()) if n_succ else None,
        "min_steps_success": int(result["steps"][succ].min()) if n_succ else None,
        "mean_windows_passed": float(result["windows"].mean()),
        "events": {name: counts.get(name, 0) for name in ENDING_EVENTS},
        "time_optimal_steps": time_optimal_steps(params),
        "time_optimal_steps_paper_mean": time_optimal_steps(params, params.action_bound * float(
            torch.tanh(torch.tensor(params.action_bound)))),
        "trajectories": [{"xyz": p, "success": bool(succ[i]), "event": EVENT_NAMES[int(event[i])]}
                         for i, p in enumerate(paths)],
    }
    if body is not None:
        hidden = list(body.num_hidden_neurons)
        spikes = None
        if recorder is not None:
            out["spikes"] = recorder.summary()
            spikes = [out["spikes"][f"layer{i + 1}"]["spikes_per_decision"] for i in range(len(hidden))]
            for i in range(len(hidden)):
                out["spikes"][f"layer{i + 1}"]["spikes_per_episode"] = spikes[i] * out["mean_steps"]
        out["energy"] = energy_per_decision(spikes, 6, hidden, sum(body.head_sizes))
    return out
