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
        params = self.params
        ay = -self.kp * (state[:, 1] - params.window_center_y) - self.kd * state[:, 4]
        az = -self.kp * (state[:, 2] - params.window_center_z) - self.kd * state[:, 5]
        ax = torch.full_like(ay, params.action_bound)
        return torch.stack([ax, ay, az], -1).clamp(-params.action_bound, params.action_bound)


class LayoutPlanner:
    """The task family's upper reference: a PD planner that reads the true layout of each row of ``env`` (a
    :class:`~uav_snn_rl.envs.UAVTaskEnv`), never the noisy observation.

    It steers y and z to the centre of the target plane's nearest opening with a braking-limited lateral speed,
    ``v* = sign(e) * min(v_max, sqrt(2 * a_lat * |e|))``, and flies x only as fast as the lateral error allows
    the opening to be reached before its plane: ``vx* = clip(dx / (2 sqrt(|e| / a_lat) + t_margin), 0.5, v_max)``.
    """

    def __init__(self, env, a_lat: float = 0.4, kv: float = 1.0, t_margin: float = 1.0):
        self.env, self.a_lat, self.kv, self.t_margin = env, a_lat, kv, t_margin
        self.params = env.params

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        from uav_snn_rl.envs.layouts import nearest_opening

        params = self.params
        view = self.env.geometry().view(self.env._state.target)
        x, y, z = state[:, 0], state[:, 1], state[:, 2]
        cy, cz, _, _, _ = nearest_opening(view, y, z)
        xt = view.x
        lateral = []
        t_need = torch.zeros_like(x)
        for e, v in ((cy - y, state[:, 4]), (cz - z, state[:, 5])):
            v_star = torch.sign(e) * torch.sqrt(2 * self.a_lat * e.abs()).clamp(max=params.v_max)
            lateral.append(self.kv * (v_star - v))
            t_need = torch.maximum(t_need, 2 * torch.sqrt(e.abs() / self.a_lat))
        vx_star = ((xt - x) / (t_need + self.t_margin)).clamp(0.5, params.v_max)
        ax = self.kv * (vx_star - state[:, 3])
        return torch.stack([ax, *lateral], -1).clamp(-params.action_bound, params.action_bound)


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
