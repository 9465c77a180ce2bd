"""Each body's upper reference controller, privileged (it reads the env's true state, layout, wind and delay):
the point mass's :class:`PDController` on the paper track and :class:`LayoutPlanner` on a level, the quadrotor's
:class:`QuadrotorPlanner` on any track. They act on the raw state and output env-scale actions. Each body kind names its
own in :data:`uav_snn_rl.envs.bodies.REFERENCES`; ``uav-snn-eval policy=pd`` flies it and imitation learns from
it.
"""

from __future__ import annotations

import math

import torch

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.dynamics import TaskParams
from uav_snn_rl.envs.layouts import nearest_opening
from uav_snn_rl.envs.quadrotor import QUAT, rotation_matrix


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


class QuadrotorPlanner:
    """The quadrotor's upper reference: a cascaded geometric controller on the layout planner's waypoints.

    It reads each row's true state, attitude, layout, wind and delay (never the noisy observation; the wind is
    fed forward, the attitude and velocity gains divided by ``1 + delay_gain * d`` for a delay of d steps).
    Position -> desired velocity as :class:`LayoutPlanner`, in metres (``v* = sign(e) min(v_max,
    sqrt(2 a_lat |e|))`` to the centre of the target's nearest opening, ``vx*`` slowed so the opening is reached
    before its plane) -> desired acceleration ``kv (v* - v)`` -> thrust vector ``F = m (a + g e3) + drag v``,
    tilted at most ``max_tilt`` -> collective thrust ``F . R e3`` and attitude ``R_d`` (body z along F, yaw 0)
    -> body rates ``-k_att vee(R_d^T R - R^T R_d) / 2``, normalised to the CTBR command.
    """

    def __init__(
        self, env, v_max=3.0, a_lat=2.0, kv=4.0, k_att=8.0, max_tilt=45.0, t_margin=0.3, v_min=0.5, delay_gain=0.6
    ):
        self.env, self.params, self.quad = env, env.params, env.body.p
        self.v_max, self.a_lat, self.kv, self.k_att, self.t_margin, self.v_min = (
            v_max,
            a_lat,
            kv,
            k_att,
            t_margin,
            v_min,
        )
        self.delay_gain = delay_gain
        self.tan_tilt = math.tan(math.radians(max_tilt))

    def _waypoint(self, state):
        """(x of the target plane, centre y, centre z) in task units, per row."""
        env, params = self.env, self.params
        target, geo, ops = env._state.target, env.geometry(), dynamics.array_namespace(state)
        cy, cz, _, _ = geo.opening(ops, params, env._state, target, state[:, 1], state[:, 2])
        xt = geo.plane(ops, params, target)
        return xt, cy + torch.zeros_like(xt), cz + torch.zeros_like(xt)  # the paper's centre is a number

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        q, s = self.quad, self.quad.scale
        xt, cy, cz = self._waypoint(state)
        pos, vel = state[:, :3] * s, state[:, 3:] * s
        t_need = torch.zeros_like(xt)
        v_star = []
        for e in ((cy - state[:, 1]) * s, (cz - state[:, 2]) * s):
            v_star.append(torch.sign(e) * torch.sqrt(2 * self.a_lat * e.abs()).clamp(max=self.v_max))
            t_need = torch.maximum(t_need, 2 * torch.sqrt(e.abs() / self.a_lat))
        vx_star = ((xt * s - pos[:, 0]) / (t_need + self.t_margin)).clamp(self.v_min, self.v_max)
        delay = self.env.disturbances.delay.to(pos.dtype)  # the episode's true actuation delay (0 off a level)
        k_att = (self.k_att / (1.0 + self.delay_gain * delay)).unsqueeze(-1)
        kv = (self.kv / (1.0 + 0.5 * self.delay_gain * delay)).unsqueeze(-1)
        accel = kv * (torch.stack([vx_star, *v_star], -1) - vel)
        force = q.mass * accel + q.drag * vel
        if self.env.disturbances.active:  # the true wind and gust, as the body feels them (feedforward)
            dist = self.env.disturbances
            force = force - (dist.wind + dist.gust) * (q.mass * q.gravity / self.params.action_bound)
        force[:, 2] = (force[:, 2] + q.mass * q.gravity).clamp(min=0.2 * q.mass * q.gravity)
        lateral = force[:, :2].norm(dim=-1, keepdim=True)
        limit = force[:, 2:] * self.tan_tilt
        force[:, :2] = force[:, :2] * torch.where(lateral > limit, limit / lateral.clamp(min=1e-9), 1.0)
        rot = rotation_matrix(self.env._state.body[:, QUAT])
        thrust = (force * rot[:, :, 2]).sum(-1)
        b3 = force / force.norm(dim=-1, keepdim=True)
        b2 = torch.linalg.cross(b3, torch.tensor([1.0, 0.0, 0.0]).expand_as(b3))
        b2 = b2 / b2.norm(dim=-1, keepdim=True)
        b1 = torch.linalg.cross(b2, b3)
        rot_d = torch.stack([b1, b2, b3], -1)
        err = rot_d.transpose(-1, -2) @ rot - rot.transpose(-1, -2) @ rot_d
        e_rot = 0.5 * torch.stack([err[:, 2, 1], err[:, 0, 2], err[:, 1, 0]], -1)
        rates = -k_att * e_rot / torch.tensor(q.max_rate)
        collective = 2.0 * thrust / q.max_thrust - 1.0
        return torch.cat([collective.unsqueeze(-1), rates], -1).clamp(-1.0, 1.0)


def point_mass_reference(env):
    """The point mass's reference: the PD controller on the paper track, the layout planner on a level."""
    return PDController(env.params) if env.task is None else LayoutPlanner(env)


def quadrotor_reference(env):
    """The quadrotor's reference on any track, with its airframe's own gains (``Quadrotor.reference``)."""
    return QuadrotorPlanner(env, **env.body.reference)
