"""Simple controllers to see a learned policy beside: a PD controller and uniform random actions.

They act on the raw state and output env-scale accelerations (the env clips them to +-action_bound).
"""

from __future__ import annotations

import torch

from uav_snn_rl.envs.dynamics import TaskParams


class PDController:
    """Full thrust along x; PD centring on the window centre in y and z: a = -kp * offset - kd * velocity."""

    def __init__(self, params: TaskParams, kp: float = 0.15, kd: float = 0.6):
        self.params, self.kp, self.kd = params, kp, kd

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        p = self.params
        ay = -self.kp * (state[:, 1] - p.window_center_y) - self.kd * state[:, 4]
        az = -self.kp * (state[:, 2] - p.window_center_z) - self.kd * state[:, 5]
        ax = torch.full_like(ay, p.action_bound)
        return torch.stack([ax, ay, az], -1).clamp(-p.action_bound, p.action_bound)


class RandomController:
    """Uniform accelerations in [-bound, bound]^3 from its own generator."""

    def __init__(self, params: TaskParams, seed: int = 0):
        self.bound = params.action_bound
        self.gen = torch.Generator().manual_seed(seed)

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        return (torch.rand(state.shape[0], 3, generator=self.gen) * 2 - 1) * self.bound


def time_optimal_steps(params: TaskParams, accel: float | None = None) -> int:
    """Steps from the start (x0, at rest) to cross the last plane accelerating at ``accel`` along x."""
    a = params.action_bound if accel is None else accel
    x, v = max(0.0, params.entry_x - params.start_offset), 0.0
    last = params.planes[-1]
    for step in range(1, params.max_steps + 1):
        v = min(v + a * params.dt, params.v_max)
        x = x + v * params.dt
        if x >= last:
            return step
    return params.max_steps
