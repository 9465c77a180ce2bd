"""The two collectors: one complete episode per update (the paper protocol) and TorchRL's ``Collector`` over
many envs (the fast preset).

TorchRL's ``Collector`` yields fixed-size frame batches, which would mix episodes and collect with a stale
policy; the paper updates after every episode. :class:`EpisodeCollector` flies one episode to its end with the
current policy (a lean tensor loop bit-equal to ``env.rollout``, or ``env.rollout`` itself) and sets the
curriculum's window size before each episode. :class:`VectorCollector` wraps TorchRL's ``Collector`` and can
checkpoint its in-flight episodes (relying on two private attributes, ``_carrier`` and ``_traj_pool``, of the
torchrl version pyproject.toml pins).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import InteractionType, interaction_type
from torchrl.envs import EnvBase

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.torchrl_env import transition
from uav_snn_rl.envs.transforms import FeatureNorm, TanhActionScaling, TaskObservationNorm
from uav_snn_rl.models import GaussianPolicyHead, policy_head
from uav_snn_rl.models.factory import ACTION_DISTRIBUTION, SPIKES_KEY


class EpisodeCollector:
    """Yields ``[1, T]`` tensordicts, each one whole episode of a single-env ``env``.

    Args:
        env: a (transformed) :class:`~uav_snn_rl.envs.UAVWindowEnv` or level env with ``num_envs=1``.
        policy: the actor; run without gradient in its default (stochastic) mode.
        window_size_fn: episode index -> opening size (the curriculum); ``None`` leaves the env's.
        start_episode: the index of the first episode (non-zero when resuming).
        lean: run the episode in a plain tensor loop instead of ``env.rollout`` when ``env`` is
            :func:`~uav_snn_rl.envs.make_env`'s and ``policy`` :func:`~uav_snn_rl.models.make_actor`'s. It
            makes the same calls in the same order, so it returns the same tensordict bit for bit (a test
            checks it) -- without the per-step tensordict work, which costs more than the step itself.
        compile_dynamics: ``torch.compile`` the env's step function for the lean loop (batch 1, static).

    What the lean loop relies on (and checks before it is used, else ``env.rollout`` runs), for the paper task
    and every level alike:
      * the env's own pieces: :meth:`UAVWindowEnv.reset_all` and :meth:`UAVWindowEnv.step_outputs` (the same
        pure transition that ``env.step`` runs);
      * the transforms' own functions: the observation norm's ``observe`` (:class:`TaskObservationNorm`'s
        :func:`~uav_snn_rl.envs.dynamics.observation_from_raw`, a level's :class:`FeatureNorm`) and
        :meth:`TanhActionScaling.squash`; ``compile_dynamics`` compiles the paper env's transition with its
        observation (a level's step is compiled by its env, ``compile_transition=True``);
      * the actor's own pieces: its :class:`GaussianPolicyHead` and its distribution
        (:data:`~uav_snn_rl.models.factory.ACTION_DISTRIBUTION`), sampled and scored as ``ProbabilisticActor``
        does (``rsample`` then ``log_prob``). Building that distribution each step costs about 60 us more than
        the same ops written out (timeit on a 1 x 3 batch, 2-core host), 1-2% of a paper-protocol episode:
        the price of sampling with the actor's own class instead of a copy of it.
    """

    def __init__(
        self,
        env: EnvBase,
        policy,
        window_size_fn: Callable[[int], float] | None = None,
        start_episode: int = 0,
        total_episodes: int | None = None,
        lean: bool = True,
        compile_dynamics: bool = False,
    ):
        if env.batch_size != torch.Size([1]):
            raise ValueError(f"EpisodeCollector needs a single env, got batch size {tuple(env.batch_size)}")
        self.env, self.policy, self.window_size_fn = env, policy, window_size_fn
        self.episode = int(start_episode)
        self.total_episodes = total_episodes
        self.max_steps = env.base_env.params.max_steps if hasattr(env, "base_env") else 10_000
        self._head = _gaussian_head(policy)
        self._norm, self._scaling = _agent_transforms(env)
        self.lean = bool(lean) and self._head is not None and self._scaling is not None
        # the one place the levels differ: the paper env's transition and observation compile into one graph; a
        # level's lean step is its env's own (compiled by compile_transition=True), observed by its FeatureNorm
        paper = isinstance(self._norm, TaskObservationNorm)
        transition_fn = _observed_transition if paper else None
        self._transition = torch.compile(transition_fn, dynamic=False) if compile_dynamics and paper else transition_fn

    def __iter__(self) -> Iterator[TensorDictBase]:
        while self.total_episodes is None or self.episode < self.total_episodes:
            yield self.collect_one()

    @torch.no_grad()
    def collect_one(self) -> TensorDictBase:
        base = self.env.base_env if hasattr(self.env, "base_env") else self.env
        if self.window_size_fn is not None:
            base.set_window_size(self.window_size_fn(self.episode))
        if self.lean and interaction_type() in (None, InteractionType.RANDOM):  # the lean loop samples
            data = self._lean_rollout(base)
        else:
            data = self.env.rollout(self.max_steps + 1, self.policy, break_when_any_done=True, auto_reset=True)
        self.episode += 1
        return data

    def _lean_rollout(self, base) -> TensorDictBase:
        """``env.rollout(policy)`` for one episode, as plain tensor code (see the class docstring)."""
        head, observe = self._head, self._norm.observe
        dist_class, dist_kwargs = ACTION_DISTRIBUTION
        with_spikes = SPIKES_KEY in self.policy.out_keys
        cur = base.reset_all()
        cur["observation"] = observe(cur)
        roots, nexts = [], []
        for _ in range(self.max_steps + 1):
            loc, scale, spikes = head(cur["observation"])
            dist = dist_class(loc, scale, **dist_kwargs)
            action = dist.rsample()
            step = {"loc": loc, "scale": scale, "action": action, "action_log_prob": dist.log_prob(action)}
            if with_spikes:
                step[SPIKES_KEY] = spikes
            roots.append({**cur, **step})
            nxt = base.step_outputs(self._scaling.squash(action), self._transition)
            if "observation" not in nxt:
                nxt["observation"] = observe(nxt)
            nexts.append(nxt)
            if bool(nxt["done"].any()):
                break
            cur = {k: v for k, v in nxt.items() if k != "reward"}
        data = TensorDict({k: torch.stack([r[k] for r in roots], dim=1) for k in roots[0]}, batch_size=[1, len(roots)])
        data["next"] = TensorDict(
            {k: torch.stack([n[k] for n in nexts], dim=1) for k in nexts[0]}, batch_size=[1, len(nexts)]
        )
        return data


def _observed_transition(state, episode_reward, action, params, *track, body=dynamics.POINT_MASS):
    """The env's transition followed by the observation transform (one graph when compiled); ``track``: the
    geometry, disturbance and sensor noise :meth:`UAVWindowEnv.step_outputs` hands over."""
    state, episode_reward, out = transition(state, episode_reward, action, params, *track, body=body)
    out["observation"] = dynamics.observation_from_raw(out["state"], out["target_x"].squeeze(-1), params)
    return state, episode_reward, out


def _gaussian_head(policy) -> GaussianPolicyHead | None:
    """The actor's :class:`GaussianPolicyHead` when ``policy`` is :func:`make_actor`'s, else None."""
    try:
        module = policy_head(policy)
    except ValueError:
        return None
    ok = list(policy.in_keys) == ["observation"] and policy.out_keys[:2] == ["loc", "scale"]
    return module if ok else None


def _agent_transforms(env) -> tuple:
    """``(observation norm, TanhActionScaling)`` when ``env`` is :func:`make_env`'s (an observation norm,
    :class:`TaskObservationNorm` or a level's :class:`FeatureNorm`, then tanh scaling, nothing else), else
    ``(None, None)``."""
    transform = getattr(env, "transform", None)
    parts = list(transform) if transform is not None else []
    kinds = [type(t) for t in parts]
    if kinds not in ([TaskObservationNorm, TanhActionScaling], [FeatureNorm, TanhActionScaling]):
        return None, None
    return parts[0], parts[1]


class VectorCollector:
    """Fixed-size batches from many environments at once, through TorchRL's ``Collector``.

    Episodes run on across batches (the return module handles the cut); the curriculum is driven by the
    count of finished episodes: before each batch, rows that will reset get the size for that count.
    Yields ``[num_envs, T]`` tensordicts.
    """

    def __init__(
        self,
        env: EnvBase,
        policy,
        frames_per_batch: int,
        window_size_fn: Callable[[int], float] | None = None,
        start_episode: int = 0,
    ):
        from torchrl.collectors import Collector

        self.env, self.window_size_fn, self.episode = env, window_size_fn, int(start_episode)
        # the spiking policy starts every decision from rest (no state across env steps): nothing to register
        self.collector = Collector(
            env,
            policy,
            frames_per_batch=frames_per_batch,
            total_frames=-1,
            trust_policy=True,
            auto_register_policy_transforms=False,
        )
        self._iter = iter(self.collector)

    def collect_one(self) -> TensorDictBase:
        if self.window_size_fn is not None:
            self.env.base_env.set_window_size(self.window_size_fn(self.episode))
        data = next(self._iter)
        self.episode += int(data.get(("next", "done")).sum())
        return data

    def state(self) -> dict:
        """What the next batch depends on besides the env, the networks and the RNGs: TorchRL's collector
        counters and its carrier (the in-flight episodes' last step, which TorchRL does not serialise)."""
        counters = {
            k: v for k, v in self.collector.state_dict().items() if k not in ("policy_state_dict", "env_state_dict")
        }  # saved elsewhere in the checkpoint
        return {"collector": counters, "carrier": self.collector._carrier.clone()}

    def load_state(self, saved: dict) -> None:
        """Continue exactly where :meth:`state` was taken (after the env's own state has been restored).
        Relies on TorchRL's ``Collector._carrier``, the tensordict its rollout starts from."""
        collector = self.collector
        collector.load_state_dict(saved["collector"], strict=False)
        if "traj_pool" in saved["collector"]:  # load_state_dict drew new ids for a fresh carrier: undo that
            collector._traj_pool.load_state_dict(saved["collector"]["traj_pool"])
        collector._carrier = saved["carrier"].clone().to(self.env.device)  # checkpoints load onto the CPU

    def shutdown(self) -> None:
        self.collector.shutdown()
