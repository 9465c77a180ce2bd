"""Evaluate a policy on many episodes at once in one batched env; task, spike and energy metrics.

Each row of the batched env flies one episode; rows that have ended are ignored until the last one ends.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

from uav_snn_rl.envs import EnvSpec, is_paper
from uav_snn_rl.envs.bodies import action_bound_of
from uav_snn_rl.envs.dynamics import (
    ENDING_EVENTS,
    EVENT_NAMES,
    POINT_MASS,
    TaskParams,
)
from uav_snn_rl.envs.layouts import lateral_demand, layout_as_track
from uav_snn_rl.envs.refusals import require
from uav_snn_rl.evaluation.baselines import RandomController, reference_controller, time_optimal_steps
from uav_snn_rl.evaluation.spikes import SpikeRecorder, energy_per_decision
from uav_snn_rl.models import SpikingBody, SpikingMemoryModule, memory_transforms, network_body
from uav_snn_rl.models.factory import SPIKES_KEY, TRAINS_KEY, with_spike_trains
from uav_snn_rl.reporting.stats import wilson_interval

POLICIES = ("learned", "pd", "random")
EVAL_EPISODES = 1000  # episodes of a final evaluation (uav-snn-eval, train.eval_episodes)
KEPT_TRAJECTORIES = 20  # evaluated flights whose xyz paths are kept (the report's 3-D plot)
DEMAND_BINS = (0.0, 0.2, 0.4, 0.6, math.inf)  # lateral demand bins of a level's evaluation (offsets' training max: 0.6)
_OUTCOMES = {"reward": "episode_reward", "steps": "step_count", "windows": "passed_windows", "success": "success"}


def evaluate(
    policy: str,
    spec: EnvSpec,
    episodes: int = EVAL_EPISODES,
    seed: int = 0,
    actor=None,
    deterministic: bool = True,
    trajectories: int = KEPT_TRAJECTORIES,
    progress: Callable[[int, int, int], None] | None = None,
) -> dict:
    """Run ``episodes`` episodes of ``policy`` ("learned" needs ``actor``) and return the metrics dict.

    ``spec``: the env flown (:class:`~uav_snn_rl.envs.EnvSpec`: its physics, level, body, range set and opening
    size; its training-only options are left out). On a level ``pd`` is the :class:`LayoutPlanner`, which reads
    each episode's true layout; with a quadrotor body its :class:`QuadrotorPlanner` on every track.
    ``progress(step, episodes ended, successes so far)`` is called after every env step, if given.
    """
    require(policy in POLICIES, "policy", policy, f"one of {', '.join(POLICIES)}")
    require(episodes >= 1, "episodes", episodes, ">= 1")
    spec = spec.evaluation()
    device = _device_of(actor) if policy == "learned" and actor is not None else torch.device("cpu")
    env = spec.make_env(episodes, seed=seed, device=device)
    net = network_body(actor) if policy == "learned" and actor is not None else None
    stateful = net is not None and any(isinstance(m, SpikingMemoryModule) for m in actor.modules())
    if stateful:  # model.memory: the env marks episode starts and carries the actor's state (zeroed at reset)
        env.append_transform(memory_transforms(actor))
    act = _learned(actor, deterministic) if policy == "learned" else _baseline(policy, spec.params, seed, env.base_env)
    layout = SpikeLayout.of(net) if isinstance(net, SpikingBody) else None
    fly = dict(episodes=episodes, seed=seed, trajectories=trajectories, progress=progress)
    out = _evaluate_in(env, act, layout, policy, deterministic, spec, **fly)
    if net is not None and layout is None:  # an ANN: the energy of the same shape as MACs
        out.update(_spike_metrics(net, None, out["mean_steps"]))
    return out


@dataclass(frozen=True)
class SpikeLayout:
    """The shape of a spiking policy's network, for spike statistics and the energy estimate."""

    in_features: int
    hidden: tuple[int, ...]
    outputs: int
    num_steps: int

    @classmethod
    def of(cls, body) -> SpikeLayout:
        return cls(body.hidden[0].in_features, tuple(body.num_hidden_neurons), sum(body.head_sizes), body.num_steps)


def evaluate_act(
    act,
    layout: SpikeLayout | None,
    spec: EnvSpec,
    label: str = "learned",
    episodes: int = EVAL_EPISODES,
    seed: int = 0,
    trajectories: int = KEPT_TRAJECTORIES,
    progress: Callable[[int, int, int], None] | None = None,
) -> dict:
    """:func:`evaluate` for any deterministic policy ``act`` (tensordict -> tensordict writing ``"action"``, the
    raw ``u``; with a ``layout`` also the hidden spike trains under ``("spike_trains", "layerL")``, ``[B, T, N]``)
    flown on the same episodes as :func:`evaluate` with the same arguments."""
    spec = spec.evaluation()
    env = spec.make_env(episodes, seed=seed)
    fly = dict(episodes=episodes, seed=seed, trajectories=trajectories, progress=progress)
    return _evaluate_in(env, act, layout, label, True, spec, **fly)


def _evaluate_in(env, act, layout, policy, deterministic, spec: EnvSpec, **fly) -> dict:
    episodes, seed, params, task = fly["episodes"], fly["seed"], spec.params, spec.task
    recorder = SpikeRecorder(layout.hidden, layout.num_steps) if layout is not None else None
    n_traj = min(fly["trajectories"], episodes)
    outcome, paths, layouts, attitude = _fly(env, act, params, episodes, n_traj, recorder, fly["progress"])
    crashes = env.base_env.body.can_crash
    out = _metrics(policy, deterministic, params, episodes, spec.window_size, seed, outcome, crashes)
    if crashes:  # the point mass's time-optimal flight says nothing about it
        out.update(body=env.base_env.body.name, time_optimal_steps=None, time_optimal_steps_paper_mean=None)
    out["task"] = task.name
    out["ranges"] = None if is_paper(task) else spec.ranges
    succ = outcome["success"].bool()
    out["trajectories"] = [
        {"xyz": p, "success": bool(succ[i]), "event": EVENT_NAMES[int(outcome["event"][i])]}
        for i, p in enumerate(paths)
    ]
    if layouts is not None:  # a level: where its layouts ask for a sharp lateral move, and how that went
        out["success_by_demand"] = success_by_demand(layouts, succ, outcome["steps"])
        for i, t in enumerate(out["trajectories"]):
            t["layout"] = layout_as_track(layouts, i)
    if attitude is not None:
        for t, q in zip(out["trajectories"], attitude):
            t["attitude"] = q
    if layout is not None:
        out.update(_spike_metrics(layout, recorder, out["mean_steps"]))
    return out


def success_by_demand(layout, success: torch.Tensor, steps: torch.Tensor | None = None) -> list[dict]:
    """Episodes and success rate per :data:`DEMAND_BINS` bin of :func:`lateral_demand` (empty bins left out);
    with ``steps`` (each episode's length) also the mean length of the bin's successful flights (None if none):
    a controller that slows down where a layout asks for it flies those bins longer."""
    demand = lateral_demand(layout).cpu()
    success = success.bool().cpu()
    out = []
    for lo, hi in zip(DEMAND_BINS[:-1], DEMAND_BINS[1:]):
        rows = (demand >= lo) & (demand < hi)
        n = int(rows.sum())
        if n:
            row = {"demand": [lo, hi if math.isfinite(hi) else None], "episodes": n}
            row["success_rate"] = float(success[rows].float().mean())
            if steps is not None:
                flown = steps.cpu()[rows & success]
                row["mean_steps_success"] = float(flown.float().mean()) if flown.numel() else None
            out.append(row)
    return out


def _device_of(module) -> torch.device:
    """Where a module's parameters live (the evaluation env is built there: one device switch)."""
    return next(module.parameters()).device


def _learned(actor, deterministic: bool):
    if actor is None:
        raise ValueError("policy=learned needs an actor (a checkpoint)")
    kind = InteractionType.DETERMINISTIC if deterministic else InteractionType.RANDOM
    stateful = any(isinstance(m, SpikingMemoryModule) for m in actor.modules())
    if isinstance(network_body(actor), SpikingBody) and not stateful:
        actor = with_spike_trains(actor)  # the same weights; also writes the hidden spike trains
    # a stateful actor writes no trains (with_spike_trains refuses it): its per-layer counts are recorded

    def act(td):
        with set_interaction_type(kind):
            return actor(td)

    return act


def _baseline(policy: str, params: TaskParams, seed: int, base_env=None):
    body = POINT_MASS if base_env is None else base_env.body
    bound = action_bound_of(body, params)
    if policy == "pd":
        controller = reference_controller(base_env)
    else:
        controller = RandomController(params, seed, body.action_dim, bound)

    def act(td):
        # baselines give env-scale actions; the env transform expects raw u with a = b*tanh(u)
        a = controller(td["state"]) / bound
        td["action"] = torch.atanh(a.clamp(-1 + 1e-6, 1 - 1e-6))
        return td

    return act


@torch.no_grad()
def _fly(env, act, params: TaskParams, episodes: int, n_traj: int, recorder, progress):
    """Every row flies one episode to its end; returns (per-episode outcomes, the first rows' xyz paths)."""
    active = torch.ones(episodes, dtype=torch.bool, device=env.device)
    outcome = {k: torch.zeros(episodes, device=env.device) for k in _OUTCOMES}
    outcome["event"] = torch.zeros(episodes, dtype=torch.long, device=env.device)
    td = env.reset()
    layouts = env.base_env.layout  # each row flies one episode (None on the paper track)
    paths = [[p] for p in td["state"][:n_traj, :3].tolist()]
    base = env.base_env
    attitude = [[q] for q in base._state.body[:n_traj, :4].tolist()] if base.body.state_width else None
    for step in range(params.max_steps):
        td = act(td)
        if recorder is not None:
            layers = td.get(TRAINS_KEY, None)
            if layers is None:  # a stateful actor: its spike counts per hidden layer and decision
                recorder.add_counts(td.get(SPIKES_KEY), active)
            else:
                recorder.add([layers.get(f"layer{i + 1}").movedim(-2, 0) for i in range(len(recorder.neurons))], active)
        td = env.step(td)
        nxt = td["next"]
        done = nxt["done"].squeeze(-1)
        for i in range(n_traj):
            if active[i]:
                paths[i].append(nxt["state"][i, :3].tolist())
                if attitude is not None:  # the body's quaternion (the quadrotor's), for the pictures
                    attitude[i].append(base._state.body[i, :4].tolist())
        ended = done & active
        if bool(ended.any()):
            for name, key in _OUTCOMES.items():
                outcome[name][ended] = nxt[key].squeeze(-1)[ended].float()
            outcome["event"][ended] = nxt["event"].squeeze(-1)[ended]
        active &= ~done
        if progress is not None:
            progress(step + 1, int((~active).sum()), int(outcome["success"].sum()))
        if not bool(active.any()):
            break
        td = step_mdp(td)
    return {k: v.cpu() for k, v in outcome.items()}, paths, layouts, attitude


def _metrics(policy, deterministic, params: TaskParams, episodes, window_size, seed, outcome, crashes=False) -> dict:
    """The metrics of the outcomes; ``crashes``: the body can crash (the quadrotor), so the events count it."""
    events = ENDING_EVENTS if crashes else tuple(e for e in ENDING_EVENTS if e != "crashed")
    succ = outcome["success"].bool()
    n_succ = int(succ.sum())
    counts = Counter(EVENT_NAMES[int(e)] for e in outcome["event"])
    steps = outcome["steps"]
    paper_mean = params.action_bound * float(torch.tanh(torch.tensor(params.action_bound)))
    return {
        "policy": policy,
        "deterministic": bool(deterministic) if policy == "learned" else None,
        "episodes": episodes,
        "window_size": window_size,
        "seed": seed,
        "success_rate": n_succ / episodes,
        "success_ci95": list(wilson_interval(n_succ, episodes)),
        "mean_reward": float(outcome["reward"].mean()),
        "mean_steps": float(steps.mean()),
        "mean_steps_success": float(steps[succ].mean()) if n_succ else None,
        "min_steps_success": int(steps[succ].min()) if n_succ else None,
        "mean_windows_passed": float(outcome["windows"].mean()),
        "events": {name: counts.get(name, 0) for name in events},
        "time_optimal_steps": time_optimal_steps(params),
        "time_optimal_steps_paper_mean": time_optimal_steps(params, paper_mean),
    }


def _spike_metrics(body, recorder, mean_steps: float) -> dict:
    """Spike statistics and the energy estimate of a :class:`SpikeLayout` (or an ANN body: energy only)."""
    if isinstance(body, SpikeLayout):
        hidden, in_features, outputs = list(body.hidden), body.in_features, body.outputs
    else:
        hidden, in_features, outputs = list(body.num_hidden_neurons), body.hidden[0].in_features, sum(body.head_sizes)
    out, spikes = {}, None
    if recorder is not None:
        out["spikes"] = recorder.summary()
        spikes = [out["spikes"][f"layer{i + 1}"]["spikes_per_decision"] for i in range(len(hidden))]
        for i in range(len(hidden)):
            out["spikes"][f"layer{i + 1}"]["spikes_per_episode"] = spikes[i] * mean_steps
    out["energy"] = energy_per_decision(spikes, in_features, hidden, outputs)
    return out
