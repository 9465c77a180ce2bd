"""The env's disturbances part (``docs/task.md`` "Disturbances"): wind, gusts, actuation delay, action and
sensor noise, one draw per row, from a level's ranges. Off on the paper track: nothing drawn, nothing added."""

from __future__ import annotations

import math

import torch

from uav_snn_rl.envs.layouts import toward_edges
from uav_snn_rl.envs.tasks import MAX_DELAY, RangesConfig


class Disturbances:
    """Per-row wind ``W``, gust ``G``, the delay queue of past actions and the delay ``d``, ``[num_envs, ...]``.

    ``set_ranges`` picks what new episodes draw (``None``: off, the paper track); :meth:`start` draws for the
    rows that start an episode, :meth:`apply` turns the agent's action into the applied one and the
    disturbance acceleration, :meth:`observation_noise` is the step's sensor noise (``None`` when off).
    """

    def __init__(self, num_envs: int, device, action_dim: int = 3):
        self.num_envs, self.device, self.action_dim = num_envs, device, action_dim
        self.wind = torch.zeros(num_envs, 3, device=device)
        self.gust = torch.zeros(num_envs, 3, device=device)
        self.queue = torch.zeros(num_envs, MAX_DELAY, action_dim, device=device)
        self.delay = torch.zeros(num_envs, dtype=torch.int64, device=device)
        self.ranges: RangesConfig | None = None
        self.active = False
        self.extra_std: torch.Tensor | None = None
        self.edge_power = 1.0  # < 1: the wind drawn toward its range's ends (the env sets it for training draws)

    def set_ranges(self, ranges: RangesConfig | None, extra_std=None) -> None:
        """``extra_std``: the std of a body's own sensors (the quadrotor's attitude and rates), drawn after the
        position and velocity noise."""
        self.ranges = ranges
        self.extra_std = None if extra_std is None else torch.tensor(extra_std, device=self.device)
        if ranges is None:
            self.active = False
            return
        noises = (ranges.wind, ranges.gust_sigma, ranges.obs_noise_pos, ranges.obs_noise_vel, ranges.action_noise)
        self.active = any(v > 0 for v in (*noises, ranges.delay[1]))

    def start(self, rows: torch.Tensor, rng: torch.Generator) -> None:
        """New episodes in ``rows`` (indices): a wind and a delay drawn, the gust and the queue zeroed (nothing
        without ranges: the paper track)."""
        ranges, n, dev = self.ranges, int(rows.shape[0]), self.device
        if ranges is None:
            return
        u = torch.rand((n, 3), generator=rng, device=dev)
        if self.edge_power != 1.0:
            u = toward_edges(u, self.edge_power)
        wind = (2.0 * u - 1.0) * ranges.wind
        delay = torch.randint(ranges.delay[0], ranges.delay[1] + 1, (n,), generator=rng, device=dev)
        self.wind = self.wind.index_copy(0, rows, wind)
        self.gust = self.gust.index_fill(0, rows, 0.0)
        self.queue = self.queue.index_fill(0, rows, 0.0)
        self.delay = self.delay.index_copy(0, rows, delay)

    def observation_noise(self, rng: torch.Generator) -> torch.Tensor | None:
        """``[num_envs, 6]`` sensor noise on the observed position and velocity (``[num_envs, 6 + k]`` with a
        body's own ``k`` sensors), or None without any."""
        ranges = self.ranges
        if ranges is None or (ranges.obs_noise_pos == 0 and ranges.obs_noise_vel == 0):
            return None
        extra = 0 if self.extra_std is None else int(self.extra_std.shape[0])
        n = torch.randn((self.num_envs, 6 + extra), generator=rng, device=self.device)
        std = torch.tensor([ranges.obs_noise_pos] * 3 + [ranges.obs_noise_vel] * 3, device=self.device)
        if extra:
            std = torch.cat([std, self.extra_std])
        return n * std

    def apply(self, action: torch.Tensor, rng: torch.Generator, dt: float):
        """The action the actuators apply (delayed, noisy) and the wind + gust acceleration (``None`` when off)."""
        if not self.active:
            return action, None
        ranges = self.ranges
        dim = self.action_dim
        n = torch.randn((self.num_envs, 3 + dim), generator=rng, device=self.device)
        applied = action
        if ranges.delay[1] > 0:
            delayed = self.queue.gather(1, (self.delay - 1).clamp(min=0).view(-1, 1, 1).expand(-1, 1, dim)).squeeze(1)
            applied = torch.where((self.delay > 0).unsqueeze(-1), delayed, action)
            self.queue = torch.cat([action.unsqueeze(1), self.queue[:, :-1]], dim=1)
        if ranges.action_noise > 0:
            applied = applied + ranges.action_noise * n[:, 3:]
        self.gust = self.gust - ranges.gust_theta * self.gust * dt + ranges.gust_sigma * math.sqrt(dt) * n[:, :3]
        return applied, self.wind + self.gust

    def state(self) -> dict:
        return {
            "wind": self.wind.clone(),
            "gust": self.gust.clone(),
            "queue": self.queue.clone(),
            "delay": self.delay.clone(),
        }

    def load(self, saved: dict) -> None:
        self.wind, self.gust = saved["wind"].to(self.device), saved["gust"].to(self.device)
        self.queue, self.delay = saved["queue"].to(self.device), saved["delay"].to(self.device)
