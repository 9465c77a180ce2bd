"""Controllers to see a learned policy beside: each body's reference (:mod:`uav_snn_rl.envs.references`) and
uniform random actions.

They act on the raw state and output env-scale actions: the point mass's accelerations (the env clips them to
+-action_bound), the quadrotor's CTBR command in [-1, 1].
"""

from __future__ import annotations

import torch

from uav_snn_rl.envs.bodies import reference_controller
from uav_snn_rl.envs.dynamics import TaskParams
from uav_snn_rl.envs.references import LayoutPlanner, PDController, QuadrotorPlanner

__all__ = ["LayoutPlanner", "PDController", "QuadrotorPlanner", "RandomController", "reference_controller"]


class RandomController:
    """Uniform actions in [-bound, bound]^dim from its own generator (the point mass: accelerations, dim 3)."""

    def __init__(self, params: TaskParams, seed: int = 0, dim: int = 3, bound: float | None = None):
        self.bound = params.action_bound if bound is None else bound
        self.dim = dim
        self.gen = torch.Generator().manual_seed(seed)

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        return (torch.rand(state.shape[0], self.dim, generator=self.gen) * 2 - 1) * self.bound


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
