"""The quadrotor body (issue 28; ``docs/task.md`` "The quadrotor body"): a rigid-body Crazyflie 2.x that flies the
task's tracks with attitude, body rates and four lagged motor thrusts.

It is a body part of the one env, as :class:`~uav_snn_rl.envs.dynamics.PointMass` is: ``start`` and
``integrate``. The track, rewards and events still read only position (task units) and velocity (task units per
second); the rest of its state lives in ``TaskState.body``. The action is CTBR (collective thrust and body rates,
each in [-1, 1]), tracked by a body-rate P controller and a motor mixer at the simulation rate. Torch only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.refusals import refuse

# TaskState.body columns: attitude quaternion (w, x, y, z; body -> world), body rates (rad/s), motor thrusts (N),
# the previous command (the observation's "previous action")
QUAT, RATES, MOTORS, LAST_ACTION = slice(0, 4), slice(4, 7), slice(7, 11), slice(11, 15)
STATE_WIDTH = 15
EXTRA_FEATURES = 16  # rotation matrix (9), body rates (3), previous action (4)


@dataclass(frozen=True)
class QuadrotorParams:
    """Every number of the quadrotor (sources in docs/task.md); validated on construction, one line naming the key."""

    mass: float = 0.027  # kg
    arm: float = 0.0397  # m, centre to motor (X configuration)
    inertia: tuple[float, float, float] = (1.4e-5, 1.4e-5, 2.17e-5)  # kg m^2, diagonal
    kf: float = 3.16e-10  # N / rpm^2 (thrust = kf * rpm^2)
    km: float = 7.94e-12  # N m / rpm^2 (yaw torque = km * rpm^2): torque per thrust km / kf
    thrust_to_weight: float = 2.25  # 4 * f_max / (m g)
    motor_tau: float = 0.03  # s, first-order lag of each motor's thrust
    drag: float = 0.0056  # kg/s, linear drag F = -drag * v
    gravity: float = 9.81  # m/s^2
    max_rate: tuple[float, float, float] = (8.0, 8.0, 3.0)  # rad/s, the body rates at command +-1
    rate_gain: tuple[float, float, float] = (20.0, 20.0, 10.0)  # 1/s, the body-rate P controller
    sim_dt: float = 0.004  # s, the simulation step (250 Hz)
    control_dt: float = 0.04  # s, the control step (25 Hz): a whole number of simulation steps
    tilt_limit: float = 60.0  # deg, a tilt beyond it is a crash
    scale: float = 0.1  # m per task unit: the box 100 is 10 m, a 20-wide opening 2 m
    speed_scale: float = 20.0  # task units/s (2 m/s): the observation divides velocities by it
    attitude_noise: float = 0.01  # std on each rotation-matrix entry, on levels with sensor noise
    rate_noise: float = 0.05  # rad/s std on each body rate, on levels with sensor noise

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))
                values = tuple(value)
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
                _refuse(f.name, value, "finite numbers" if isinstance(value, tuple) else "a finite number")
            if isinstance(value, tuple) and len(values) != 3:
                _refuse(f.name, value, "3 values (x, y, z)")
        for name in ("mass", "arm", "kf", "km", "motor_tau", "gravity", "sim_dt", "control_dt", "scale"):
            if not getattr(self, name) > 0:
                _refuse(name, getattr(self, name), "> 0")
        for name in ("drag", "attitude_noise", "rate_noise"):
            if getattr(self, name) < 0:
                _refuse(name, getattr(self, name), ">= 0")
        for name in ("inertia", "max_rate", "rate_gain"):
            if not all(v > 0 for v in getattr(self, name)):
                _refuse(name, getattr(self, name), "> 0 on every axis")
        if not self.speed_scale > 0:
            _refuse("speed_scale", self.speed_scale, "> 0")
        if not self.thrust_to_weight > 1:
            _refuse("thrust_to_weight", self.thrust_to_weight, "> 1 (else it cannot hover)")
        n = self.control_dt / self.sim_dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
            _refuse("control_dt", self.control_dt, f"a whole number of simulation steps (sim_dt={self.sim_dt!r})")
        if not 0 < self.tilt_limit < 180:
            _refuse("tilt_limit", self.tilt_limit, "in (0, 180) degrees")

    @property
    def substeps(self) -> int:
        return int(round(self.control_dt / self.sim_dt))

    @property
    def max_thrust(self) -> float:
        """Collective thrust at full command (N)."""
        return self.thrust_to_weight * self.mass * self.gravity

    @property
    def hover_command(self) -> float:
        """The collective-thrust command that holds the weight: ``2 m g / T_max - 1``."""
        return 2.0 / self.thrust_to_weight - 1.0

    def to_dict(self) -> dict:
        return asdict(self)


def _refuse(name, value, rule):
    refuse(f"quadrotor.{name}", value, rule)


def mixer_geometry(p: QuadrotorParams):
    """Motor positions (x_i, y_i) of the X frame and spin signs s_i: motor i's thrust f_i gives the torque
    (y_i f_i, -x_i f_i, s_i (km / kf) f_i) in the body frame (x forward, y left, z up)."""
    d = p.arm / math.sqrt(2.0)
    return (d, -d, -d, d), (-d, -d, d, d), (-1.0, 1.0, -1.0, 1.0)


class Quadrotor:
    """The quadrotor body: ``start`` and ``integrate`` as the point mass's, plus the observation it adds.

    One control step, with the command c = clip(action, -1, 1) held: T* = (c0 + 1)/2 * T_max, w* = c[1:] *
    max_rate; then ``substeps`` simulation steps of length h (docs/task.md "The quadrotor body", in order):
      1. rate controller: tau* = J K (w* - w) + w x J w; motor commands f* = clip(M^-1 [T*, tau*], 0, T_max/4);
      2. motors, exact first-order lag: f <- f* + (f - f*) exp(-h / motor_tau);
      3. wrench of the new thrusts: T = sum f, tau = M_tau f;
      4. semi-implicit Euler: v <- v + h ((R e3 T - drag v + F_wind) / m - g e3); p <- p + h v;
         w <- w + h J^-1 (tau - w x J w); q <- q + h/2 q * (0, w), renormalised;
      5. ground: z < 0 is clamped to 0 with v = 0 (contact), and the episode crashes.
    After the control step: a tilt beyond ``tilt_limit`` crashes; the box test is the point mass's (x, y in
    [0, box], z <= box), clipped back into the box.
    """

    name = "quadrotor"
    action_dim = 4
    command_bound = 1.0  # the normalised CTBR command's bound
    state_width = STATE_WIDTH
    extra_features = EXTRA_FEATURES
    can_crash = True

    def __init__(self, params: QuadrotorParams | None = None, name: str = "quadrotor", reference: dict | None = None):
        self.name = name  # body=NAME (envs/bodies.py)
        # the gains of its reference controller that differ from QuadrotorPlanner's (tuned for the Crazyflie)
        self.reference = dict(reference or {})
        self.p = p = params or QuadrotorParams()
        self.f_max = p.max_thrust / 4.0
        self.alpha = math.exp(-p.sim_dt / p.motor_tau)
        self.cos_tilt = math.cos(math.radians(p.tilt_limit))
        self.kappa = p.km / p.kf
        self.xs, self.ys, self.spins = mixer_geometry(p)

    def __eq__(self, other):  # equal parameters, the same body (torch.compile's guards, config checks)
        return isinstance(other, Quadrotor) and other.p == self.p

    def __hash__(self):
        return hash((Quadrotor, self.p))

    def action_bound(self, params: dynamics.TaskParams) -> float:
        """The bound of its normalised command: 1 (whatever ``env.action_bound`` says of the point mass)."""
        return self.command_bound

    def control_dt(self, params: dynamics.TaskParams) -> float:
        """Seconds per decision (the gust's time step): its own ``control_dt``."""
        return self.p.control_dt

    def check_level(self, level) -> None:
        """Its feature scale reads the velocities where the absolute layout has them."""
        if level is not None and level.observation != "absolute":
            rule = f"absolute with body={self.name} (its speed features are scaled for the absolute layout)"
            refuse("task.observation", level.observation, rule)

    def speed_limit(self, params: dynamics.TaskParams) -> float:
        """No speed limit but its own physics."""
        return float("inf")

    # ------------------------------------------------------------------------------------------ start
    def rest(self, n: int, device) -> torch.Tensor:
        """``[n, 15]`` body state of a level hover: identity attitude, no rates, hover thrusts, hover command."""
        p = self.p
        row = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] + [p.mass * p.gravity / 4.0] * 4 + [p.hover_command, 0.0, 0.0, 0.0]
        return torch.tensor(row, dtype=torch.float32, device=device).expand(n, STATE_WIDTH).clone()

    def start(self, window, noise, params: dynamics.TaskParams, entry=None) -> dynamics.TaskState:
        """The point mass's start (position, velocity in task units and units/s), hovering level."""
        fresh = dynamics.POINT_MASS.start(window, noise, params, entry)
        return fresh._replace(body=self.rest(fresh.pos.shape[0], fresh.pos.device))

    # -------------------------------------------------------------------------------------- integrate
    def integrate(self, xp, k, state: dynamics.TaskState, action, disturbance=None) -> dynamics.Moved:
        """One control step (task units, units/s; torch only).
        ``disturbance`` (``[B, 3]``, a level's wind + gust acceleration as the point mass feels it) acts as the
        force ``m g d / env.action_bound``: the same share of the weight as of the point mass's thrust limit."""
        if xp is not dynamics._TorchOps:
            raise ValueError("body=quadrotor runs on torch tensors only (the TorchRL env)")
        p, s = self.p, self.p.scale
        c = action.clamp(-1.0, 1.0)
        thrust_cmd = (c[:, 0] + 1.0) * (0.5 * p.max_thrust)
        rate_cmd = c[:, 1:] * torch.tensor(p.max_rate, dtype=c.dtype, device=c.device)
        body = state.body
        q, w, f = body[:, QUAT].unbind(-1), body[:, RATES].unbind(-1), body[:, MOTORS].unbind(-1)
        pos_m, vel_m = state.pos * s, state.vel * s
        px, py, pz = pos_m.unbind(-1)
        vx, vy, vz = vel_m.unbind(-1)
        wind = None if disturbance is None else disturbance * (p.mass * p.gravity / k.action_bound)
        ground = torch.zeros_like(px, dtype=torch.bool)
        state_m = (px, py, pz, vx, vy, vz, q, w, f)
        for _ in range(p.substeps):
            state_m, contact = self._substep(state_m, thrust_cmd, rate_cmd.unbind(-1), wind)
            ground = ground | contact
        px, py, pz, vx, vy, vz, q, w, f = state_m
        pos = torch.stack((px, py, pz), -1) / s
        vel = torch.stack((vx, vy, vz), -1) / s
        qw, qx, qy, qz = q
        tilted = (1.0 - 2.0 * (qx * qx + qy * qy)) < self.cos_tilt
        crashed = ground | tilted
        oob = (pos[:, 0] < 0) | (pos[:, 0] > k.box) | (pos[:, 1] < 0) | (pos[:, 1] > k.box) | (pos[:, 2] > k.box)
        pos = pos.clamp(0.0, k.box)
        new_body = torch.stack((*q, *w, *f, *c.unbind(-1)), -1)
        return dynamics.Moved(pos, vel, oob, new_body, crashed)

    def _substep(self, st, thrust_cmd, rate_cmd, wind):
        p, h = self.p, self.p.sim_dt
        px, py, pz, vx, vy, vz, (qw, qx, qy, qz), (wx, wy, wz), f = st
        jx, jy, jz = p.inertia
        kx, ky, kz = p.rate_gain
        # 1. body-rate P controller with the gyroscopic feedforward, then the mixer
        gx, gy, gz = (jz - jy) * wy * wz, (jx - jz) * wz * wx, (jy - jx) * wx * wy  # w x J w
        tx = jx * kx * (rate_cmd[0] - wx) + gx
        ty = jy * ky * (rate_cmd[1] - wy) + gy
        tz = jz * kz * (rate_cmd[2] - wz) + gz
        d2 = 4.0 * (self.xs[0] ** 2)  # sum of y_i^2 = sum of x_i^2 = 4 d^2
        f_cmd = [
            (0.25 * thrust_cmd + tx * (yi / d2) - ty * (xi / d2) + tz * (si / (4.0 * self.kappa))).clamp(
                0.0, self.f_max
            )
            for xi, yi, si in zip(self.xs, self.ys, self.spins)
        ]
        # 2. motors: exact first-order lag over h
        f = [fc + (fi - fc) * self.alpha for fi, fc in zip(f, f_cmd)]
        # 3. wrench of the new thrusts
        thrust = f[0] + f[1] + f[2] + f[3]
        mx = sum(yi * fi for yi, fi in zip(self.ys, f))
        my = sum(-xi * fi for xi, fi in zip(self.xs, f))
        mz = sum((si * self.kappa) * fi for si, fi in zip(self.spins, f))
        # 4. semi-implicit Euler: velocities first, then positions and attitude with the new velocities
        bx, by, bz = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)  # R e3
        inv_m = 1.0 / p.mass
        ax = (bx * thrust - p.drag * vx) * inv_m
        ay = (by * thrust - p.drag * vy) * inv_m
        az = (bz * thrust - p.drag * vz) * inv_m - p.gravity
        if wind is not None:
            ax, ay, az = ax + wind[:, 0] * inv_m, ay + wind[:, 1] * inv_m, az + wind[:, 2] * inv_m
        vx, vy, vz = vx + h * ax, vy + h * ay, vz + h * az
        px, py, pz = px + h * vx, py + h * vy, pz + h * vz
        wx = wx + h * (mx - gx) / jx
        wy = wy + h * (my - gy) / jy
        wz = wz + h * (mz - gz) / jz
        hh = 0.5 * h
        nw = qw + hh * (-qx * wx - qy * wy - qz * wz)
        nx = qx + hh * (qw * wx + qy * wz - qz * wy)
        ny = qy + hh * (qw * wy - qx * wz + qz * wx)
        nz = qz + hh * (qw * wz + qx * wy - qy * wx)
        inv = torch.rsqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        q = (nw * inv, nx * inv, ny * inv, nz * inv)
        # 5. ground contact
        contact = pz < 0.0
        pz = pz.clamp(min=0.0)
        vx, vy, vz = (torch.where(contact, 0.0, v) for v in (vx, vy, vz))
        return (px, py, pz, vx, vy, vz, q, (wx, wy, wz), f), contact

    # ------------------------------------------------------------------------------------ observation
    def feature_scale(self, target_scale: torch.Tensor) -> torch.Tensor:
        """The level's (or the paper's 6-D) target features' scale, speeds by ``speed_scale``, then 1 for the
        rotation matrix, ``max_rate`` for the rates and 1 for the previous command."""
        target = target_scale.clone()
        target[3:6] = self.p.speed_scale
        extra = [1.0] * 9 + list(self.p.max_rate) + [1.0] * 4
        return torch.cat([target, torch.tensor(extra, dtype=torch.float32)])

    def noise_std(self, ranges) -> list[float] | None:
        """Per-column std of the attitude and rate sensor noise (12) on a level with sensor noise, else None."""
        if ranges is None or (ranges.obs_noise_pos == 0 and ranges.obs_noise_vel == 0):
            return None
        return [self.p.attitude_noise] * 9 + [self.p.rate_noise] * 3

    def features(self, state: dynamics.TaskState, target: torch.Tensor, noise=None) -> torch.Tensor:
        """``target`` (``[B, n]``, the level's features or the paper's 6 raw target features) followed by the
        rotation matrix (row-major), the body rates and the previous command; ``noise`` ``[B, 12]`` on the
        matrix and the rates."""
        b = state.body
        extra = torch.cat([rotation_matrix(b[:, QUAT]).flatten(-2), b[:, RATES]], -1)
        if noise is not None:
            extra = extra + noise
        return torch.cat([target, extra, b[:, LAST_ACTION]], -1)


def rotation_matrix(q: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` body -> world rotation of unit quaternions ``[..., 4]`` (w, x, y, z)."""
    w, x, y, z = q.unbind(-1)
    rows = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


paper_target_features = dynamics.PaperGeometry.target_features  # the paper track's, in physical units


QUADROTOR = Quadrotor()  # the default Crazyflie; envs/bodies.py names it

# An inspection-class quadrotor: PX4's Gazebo x500 (PX4/PX4-gazebo-models models/x500_base/model.sdf and
# models/x500/model.sdf; every number and its derivation in docs/task.md, "The inspection-class body").
X500_PARAMS = QuadrotorParams(
    mass=2.064,  # kg: base 2.0 + four 0.016 kg rotors
    arm=0.2461,  # m: rotors at (+-0.174, +-0.174)
    inertia=(0.0238, 0.0239, 0.0440),  # kg m^2: base link plus the rotor links (parallel axes)
    kf=9.375e-8,  # N / rpm^2: motorConstant 8.54858e-6 N / (rad/s)^2
    km=1.500e-9,  # N m / rpm^2: momentConstant 0.016 m x kf
    thrust_to_weight=1.69,  # 4 kf w_max^2 / (m g), maxRotVelocity 1000 rad/s
    motor_tau=0.025,  # s: timeConstantDown (Up is 0.0125); one lag, the slower
    drag=0.25,  # kg/s: rotorDragCoefficient 8.06e-5 x 4 rotors x the hover speed 770 rad/s
    max_rate=(3.84, 3.84, 3.49),  # rad/s: PX4's MC_ROLLRATE_MAX, MC_PITCHRATE_MAX 220, MC_YAWRATE_MAX 200 deg/s
    rate_gain=(10.0, 10.0, 5.0),  # 1/s: ours (half the Crazyflie's), below the motors' 1/tau = 40/s
)
# its reference tilts at most 30 deg (45 needs 1.41 of its 1.69 thrust-to-weight just to hold height) and
# steers more gently than the Crazyflie's; how these were chosen: tools/reference_gains.py, docs/task.md
X500 = Quadrotor(X500_PARAMS, name="x500", reference={"max_tilt": 30.0, "kv": 2.0, "a_lat": 1.0})
