"""The window-flight task, written once as tensor functions.

Everything the task means -- dynamics, events, every reward term -- lives here, batched over a leading
dimension. The TorchRL env (:mod:`uav_snn_rl.envs.torchrl_env`) and the gymnasium adapter
(:mod:`uav_snn_rl.envs.gym_env`) both call these functions, so they cannot drift apart.
The semantics follow ``spec/environment.md`` step by step; the numbered comments below are its steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import NamedTuple

import torch

# Ending events, stored as small integers in tensors; EVENT_NAMES maps them back to the spec's words.
EVENT_NONE = 0
EVENT_PASSED_WINDOW = 1
EVENT_SUCCESS = 2
EVENT_MISSED_WINDOW = 3
EVENT_OUT_OF_BOUNDS = 4
EVENT_TIMEOUT = 5
EVENT_NAMES = ("none", "passed_window", "success", "missed_window", "out_of_bounds", "timeout")
ENDING_EVENTS = ("success", "missed_window", "out_of_bounds", "timeout")

NUM_WINDOWS = 3


@dataclass(frozen=True)
class TaskParams:
    """Every number of the task; the defaults are the spec's. Validated on construction."""

    box: float = 100.0  # the box is [0, box]^3
    entry_x: float = 60.0  # x of the first window plane
    corridor_length: float = 10.0  # distance between consecutive window planes
    window_center_y: float = 50.0
    window_center_z: float = 50.0
    dt: float = 0.5  # integration step
    v_max: float = 3.0  # per-axis speed limit
    action_bound: float = 0.7  # per-axis acceleration limit (the env clips to it)
    max_steps: int = 220  # episode ends (truncated) after this many steps
    start_offset: float = 30.0  # x0 = max(0, entry_x - start_offset)
    start_pos_std: float = 5.0  # y0, z0 = centre + N(0, std)
    start_vel_std: float = 0.1  # v0 ~ N(0, std) per axis
    # terminal and event rewards
    step_penalty: float = 0.1
    window_rewards: tuple[float, float, float] = (40.0, 80.0, 150.0)
    success_reward: float = 200.0
    out_of_bounds_penalty: float = 50.0
    missed_window_penalty: float = 50.0
    timeout_penalty: float = 10.0
    # environment terms (step 4 of the spec; not added on out-of-bounds steps)
    centering_coeff: float = 0.003
    lateral_coeff: float = 0.02
    # shaping terms (step 7 of the spec; added on every step)
    progress_coeff: float = 0.25
    progress_clip: float = 0.4
    align_max: float = 0.3
    align_coeff: float = 0.1
    stability_coeff: float = 0.02
    corridor_bonus: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "window_rewards", tuple(float(r) for r in self.window_rewards))
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                _require(False, f.name, value, "a finite number")
        if len(self.window_rewards) != NUM_WINDOWS:
            raise ValueError(f"env.window_rewards needs {NUM_WINDOWS} values, got {self.window_rewards!r}")
        _require(self.box > 0, "box", self.box, "> 0")
        _require(self.dt > 0, "dt", self.dt, "> 0")
        _require(self.v_max > 0, "v_max", self.v_max, "> 0")
        _require(self.action_bound > 0, "action_bound", self.action_bound, "> 0")
        _require(float(self.max_steps).is_integer(), "max_steps", self.max_steps, "a whole number")
        _require(self.max_steps >= 1, "max_steps", self.max_steps, ">= 1")
        object.__setattr__(self, "max_steps", int(self.max_steps))
        last = self.entry_x + (NUM_WINDOWS - 1) * self.corridor_length
        _require(self.corridor_length > 0, "corridor_length", self.corridor_length, "> 0")
        _require(0 < self.entry_x and last < self.box, "entry_x", self.entry_x,
                 f"such that all window planes lie inside (0, {self.box})")
        _require(self.start_pos_std >= 0, "start_pos_std", self.start_pos_std, ">= 0")
        _require(self.start_vel_std >= 0, "start_vel_std", self.start_vel_std, ">= 0")

    @property
    def planes(self) -> tuple[float, ...]:
        return tuple(self.entry_x + i * self.corridor_length for i in range(NUM_WINDOWS))

    @property
    def corridor_reach(self) -> float:
        """How close to the target plane (in x) the corridor bonus is paid."""
        return max(1.5, self.dt * self.v_max + 0.5)

    def check_window_size(self, window: torch.Tensor | float) -> None:
        """A window must be > 0 and no larger than the box, else ValueError naming the value."""
        w = torch.as_tensor(window, dtype=torch.float64)
        bad = ~torch.isfinite(w) | (w <= 0) | (w > self.box)
        if bool(bad.any()):
            raise ValueError(
                f"window size must lie in (0, {self.box}] (the box), got {w[bad].flatten()[0].item()!r}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


def _require(ok: bool, name: str, value, rule: str) -> None:
    if not ok:
        raise ValueError(f"env.{name}={value!r} is invalid: must be {rule}")  # the config validator's words


class TaskState(NamedTuple):
    """The full state of a batch of episodes (leading dim = batch)."""

    pos: torch.Tensor  # [B, 3] float32
    vel: torch.Tensor  # [B, 3] float32
    target: torch.Tensor  # [B] int64, index of the next window to pass (3 once all are passed)
    passed: torch.Tensor  # [B] int64, windows passed so far
    steps: torch.Tensor  # [B] int64
    window: torch.Tensor  # [B, 2] float32, (w, h) of this episode's openings


class StepOutcome(NamedTuple):
    state: TaskState
    reward: torch.Tensor  # [B] float32
    terminated: torch.Tensor  # [B] bool
    truncated: torch.Tensor  # [B] bool
    event: torch.Tensor  # [B] int64, one of EVENT_*


def reset_state(window: torch.Tensor, params: TaskParams, generator: torch.Generator | None = None) -> TaskState:
    """Fresh episodes, one per row of ``window`` ([B, 2]), with the spec's start distribution."""
    noise = torch.randn((window.shape[0], 5), generator=generator, device=window.device, dtype=torch.float32)
    return start_state(window, noise, params)


def start_state(window: torch.Tensor, noise: torch.Tensor, params: TaskParams) -> TaskState:
    """:func:`reset_state` from given standard-normal ``noise`` ([B, 5]): a pure function (compilable)."""
    batch = window.shape[0]
    device = window.device
    pos = torch.empty((batch, 3), device=device, dtype=torch.float32)
    pos[:, 0] = max(0.0, params.entry_x - params.start_offset)
    pos[:, 1] = (params.window_center_y + params.start_pos_std * noise[:, 0]).clamp(0.0, params.box)
    pos[:, 2] = (params.window_center_z + params.start_pos_std * noise[:, 1]).clamp(0.0, params.box)
    vel = params.start_vel_std * noise[:, 2:5]
    zeros = torch.zeros(batch, dtype=torch.int64, device=device)
    # a copy: the caller's buffer (the env's next-episode window) must not alias the running episodes'
    return TaskState(pos, vel, zeros, zeros.clone(), zeros.clone(), window.to(torch.float32).clone())


def state_from_vector(vec: torch.Tensor, window: torch.Tensor) -> TaskState:
    """Episodes starting from given raw states ``[x, y, z, vx, vy, vz]`` ([B, 6])."""
    zeros = torch.zeros(vec.shape[0], dtype=torch.int64, device=vec.device)
    vec = vec.to(torch.float32)
    return TaskState(vec[:, :3].clone(), vec[:, 3:].clone(), zeros, zeros.clone(), zeros.clone(),
                     window.to(torch.float32).clone())


def target_plane(target: torch.Tensor, params: TaskParams) -> torch.Tensor:
    """x of the current target plane, clamped to the last window once all are passed ([B] float32)."""
    return params.entry_x + params.corridor_length * target.clamp(max=NUM_WINDOWS - 1).to(torch.float32)


def inside_opening(y: torch.Tensor, z: torch.Tensor, window: torch.Tensor, params: TaskParams) -> torch.Tensor:
    """Edges count as inside."""
    return ((y - params.window_center_y).abs() <= 0.5 * window[:, 0]) & (
        (z - params.window_center_z).abs() <= 0.5 * window[:, 1]
    )


def step(state: TaskState, action: torch.Tensor, params: TaskParams) -> StepOutcome:
    """One step of every episode in the batch, exactly as the spec's "One step, in order"."""
    p = params
    x_prev = state.pos[:, 0]
    # 1. count, clip, integrate
    steps = state.steps + 1
    accel = action.to(torch.float32).clamp(-p.action_bound, p.action_bound)
    vel = (state.vel + accel * p.dt).clamp(-p.v_max, p.v_max)
    pos = state.pos + vel * p.dt
    # 2. base step penalty
    reward = torch.full_like(x_prev, -p.step_penalty)
    # 3. out of bounds: penalty, clip back into the box, terminate; no environment terms this step
    oob = ((pos < 0.0) | (pos > p.box)).any(dim=-1)
    pos = pos.clamp(0.0, p.box)
    x, y, z = pos.unbind(-1)
    reward = reward - p.out_of_bounds_penalty * oob
    # 4. environment terms
    lateral_speed = vel[:, 1].abs() + vel[:, 2].abs()
    env_terms = p.centering_coeff * ((y - p.window_center_y).abs() + (z - p.window_center_z).abs())
    env_terms = env_terms + p.lateral_coeff * lateral_speed
    reward = reward - torch.where(oob, torch.zeros_like(env_terms), env_terms)
    # 5. window logic against the current target plane
    plane = target_plane(state.target, p)
    crossed = (x_prev < plane) & (x >= plane) & ~oob
    inside = inside_opening(y, z, state.window, p)
    passed_now = crossed & inside
    missed = crossed & ~inside
    stage = torch.tensor(p.window_rewards, dtype=torch.float32, device=pos.device)
    stage_reward = stage[state.target.clamp(max=NUM_WINDOWS - 1)]
    passed = state.passed + passed_now.long()
    target = state.target + passed_now.long()
    success = passed_now & (passed >= NUM_WINDOWS)
    reward = reward + torch.where(passed_now, stage_reward, torch.zeros_like(stage_reward))
    reward = reward + p.success_reward * success - p.missed_window_penalty * missed
    terminated = oob | missed | success
    # 6. timeout: truncated; no penalty when a window was passed on that very step
    truncated = (steps >= p.max_steps) & ~terminated
    reward = reward - p.timeout_penalty * (truncated & ~passed_now)
    # 7. shaping terms, on every step, against the target as it is after step 5
    plane_after = target_plane(target, p)
    progress = p.progress_coeff * ((plane_after - x_prev).abs() - (plane_after - x).abs())
    reward = reward + progress.clamp(-p.progress_clip, p.progress_clip)
    misalign = (y - p.window_center_y).abs() / (0.5 * state.window[:, 0]) + (z - p.window_center_z).abs() / (
        0.5 * state.window[:, 1]
    )
    reward = reward + (p.align_max - p.align_coeff * misalign).clamp(-p.align_max, p.align_max)
    reward = reward - p.stability_coeff * lateral_speed
    in_corridor = ((x - plane_after).abs() <= p.corridor_reach) & inside_opening(y, z, state.window, p)
    reward = reward + p.corridor_bonus * in_corridor
    # the ending event (priority follows the order in which the spec decides them)
    event = torch.full_like(steps, EVENT_NONE)
    event = torch.where(truncated, EVENT_TIMEOUT, event)
    event = torch.where(passed_now, EVENT_PASSED_WINDOW, event)
    event = torch.where(missed, EVENT_MISSED_WINDOW, event)
    event = torch.where(success, EVENT_SUCCESS, event)
    event = torch.where(oob, EVENT_OUT_OF_BOUNDS, event)
    new_state = TaskState(pos, vel, target, passed, steps, state.window)
    return StepOutcome(new_state, reward, terminated, truncated, event)


def ending_event(event: torch.Tensor, truncated: torch.Tensor) -> torch.Tensor:
    """The event an episode *ended* with: a timeout on which a window was passed still ended by timeout."""
    return torch.where(truncated & (event == EVENT_PASSED_WINDOW), EVENT_TIMEOUT, event)


def normalized_observation(state: TaskState, params: TaskParams) -> torch.Tensor:
    """The spec's task-relative 6-D observation ([B, 6]), clipped to [-5, 5], non-finite -> 0."""
    return observation_from_raw(
        torch.cat([state.pos, state.vel], dim=-1), target_plane(state.target, params), params
    )


def observation_from_raw(raw: torch.Tensor, plane: torch.Tensor, params: TaskParams) -> torch.Tensor:
    """Same as :func:`normalized_observation`, from a raw state ``[..., 6]`` and target plane ``[...]``."""
    # One vectorised pass over the 6 columns (a handful of kernels instead of one per column).
    # -(x - xt) is bit-equal to (xt - x), and (v - 0) to v, so this is exactly the per-column formula.
    center = torch.tensor([0.0, params.window_center_y, params.window_center_z, 0.0, 0.0, 0.0],
                          dtype=raw.dtype, device=raw.device)
    center = torch.cat([plane.unsqueeze(-1).to(raw.dtype), center[1:].expand(*plane.shape, 5)], dim=-1)
    sign = torch.tensor([-1.0, 1.0, 1.0, 1.0, 1.0, 1.0], dtype=raw.dtype, device=raw.device)
    scale = torch.tensor([params.box] * 3 + [params.v_max] * 3, dtype=raw.dtype, device=raw.device)
    obs = (raw - center).mul_(sign).div_(scale)
    return obs.nan_to_num_(nan=0.0, posinf=0.0, neginf=0.0).clamp_(-5.0, 5.0)


def check_action(action: torch.Tensor, batch: int) -> None:
    """A wrong shape or a non-finite action is a ValueError naming it, never a silent wrong state."""
    if tuple(action.shape) != (batch, 3):
        raise ValueError(f"action must have shape ({batch}, 3), got {tuple(action.shape)}")
    finite = torch.isfinite(action)
    if not bool(finite.all()):
        bad = action[~finite][0].item()
        raise ValueError(f"action must be finite, got {bad!r} in {action[~finite.all(-1)][0].tolist()}")
