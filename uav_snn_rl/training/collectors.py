"""The paper protocol's collector: one complete episode per iteration, always with the current policy.

TorchRL's ``Collector`` yields fixed-size frame batches, which would mix episodes and collect with a stale
policy; the paper updates after every episode. This iterator runs ``env.rollout`` to the episode's end and
sets the curriculum's window size before each episode.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase


class EpisodeCollector:
    """Yields ``[1, T]`` tensordicts, each one whole episode of a single-env ``env``.

    Args:
        env: a (transformed) :class:`~uav_snn_rl.envs.UAVWindowEnv` with ``num_envs=1``.
        policy: the actor; run without gradient in its default (stochastic) mode.
        window_size_fn: episode index -> opening size (the curriculum); ``None`` leaves the env's.
        start_episode: the index of the first episode (non-zero when resuming).
    """

    def __init__(self, env: EnvBase, policy, window_size_fn: Callable[[int], float] | None = None,
                 start_episode: int = 0, total_episodes: int | None = None):
        if env.batch_size != torch.Size([1]):
            raise ValueError(f"EpisodeCollector needs a single env, got batch size {tuple(env.batch_size)}")
        self.env, self.policy, self.window_size_fn = env, policy, window_size_fn
        self.episode = int(start_episode)
        self.total_episodes = total_episodes
        self.max_steps = env.base_env.params.max_steps if hasattr(env, "base_env") else 10_000

    def __iter__(self) -> Iterator[TensorDictBase]:
        while self.total_episodes is None or self.episode < self.total_episodes:
            yield self.collect_one()

    @torch.no_grad()
    def collect_one(self) -> TensorDictBase:
        base = self.env.base_env if hasattr(self.env, "base_env") else self.env
        if self.window_size_fn is not None:
            base.set_window_size(self.window_size_fn(self.episode))
        data = self.env.rollout(self.max_steps + 1, self.policy, break_when_any_done=True, auto_reset=True)
        self.episode += 1
        return data


class VectorCollector:
    """Fixed-size batches from many environments at once, through TorchRL's ``Collector``.

    Episodes run on across batches (the return module handles the cut); the curriculum is driven by the
    count of finished episodes: before each batch, rows that will reset get the size for that count.
    Yields ``[num_envs, T]`` tensordicts.
    """

    def __init__(self, env: EnvBase, policy, frames_per_batch: int,
                 window_size_fn: Callable[[int], float] | None = None, start_episode: int = 0):
        from torchrl.collectors import Collector

        self.env, self.window_size_fn, self.episode = env, window_size_fn, int(start_episode)
        self.collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=-1,
                                   trust_policy=True)
        self._iter = iter(self.collector)

    def collect_one(self) -> TensorDictBase:
        if self.window_size_fn is not None:
            self.env.base_env.set_window_size(self.window_size_fn(self.episode))
        data = next(self._iter)
        self.episode += int(data.get(("next", "done")).sum())
        return data

    def shutdown(self) -> None:
        self.collector.shutdown()
