"""The window-flight task, written once against an array namespace.

Everything the task means -- dynamics, events, every reward term -- lives here. Each function picks its
namespace ``xp`` from its input: torch tensors batched over a leading dimension (the TorchRL env,
:mod:`uav_snn_rl.envs.torchrl_env`) or one episode as numpy float32 scalars (the gymnasium adapter,
:mod:`uav_snn_rl.envs.gym_env`). Both run the same function bodies, so they cannot drift apart, and
float32 elementwise IEEE arithmetic makes them bit-equal (a test checks whole episodes).
The semantics follow ``spec/environment.md`` step by step; the numbered comments below are its steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import torch

from uav_snn_rl.envs.refusals import refuse as _refuse

# Ending events, stored as small integers in tensors; EVENT_NAMES maps them back to the spec's words.
EVENT_NONE = 0
EVENT_PASSED_WINDOW = 1
EVENT_SUCCESS = 2
EVENT_MISSED_WINDOW = 3
EVENT_OUT_OF_BOUNDS = 4
EVENT_TIMEOUT = 5
EVENT_HIT_WALL = 6  # task family only: touched a corridor wall (docs/task.md)
EVENT_CRASHED = 7  # the quadrotor only: touched the ground or tilted beyond its limit (docs/task.md)
EVENT_NAMES = ("none", "passed_window", "success", "missed_window", "out_of_bounds", "timeout", "hit_wall", "crashed")
ENDING_EVENTS = ("success", "missed_window", "out_of_bounds", "timeout", "hit_wall", "crashed")

NUM_WINDOWS = 3
# the task proper's opening size w = h (the spec; the curriculum ends here, evaluations use it by default)
FINAL_WINDOW_SIZE = 20.0


@dataclass(frozen=True)
class TaskParams:
    """Every number of the task; the defaults are the spec's. Validated on construction."""

    box: float = 100.0  # the box is [0, box]^3
    entry_x: float = 60.0  # x of the first window plane
    corridor_length: float = 10.0  # distance between consecutive window planes
    window_center_y: float = 50.0  # y of every window's centre
    window_center_z: float = 50.0  # z of every window's centre
    dt: float = 0.5  # integration step
    v_max: float = 3.0  # per-axis speed limit
    action_bound: float = 0.7  # per-axis acceleration limit (the env clips to it)
    max_steps: int = 220  # episode ends (truncated) after this many steps
    start_offset: float = 30.0  # x0 = max(0, entry_x - start_offset)
    start_pos_std: float = 5.0  # y0, z0 = centre + N(0, std)
    start_vel_std: float = 0.1  # v0 ~ N(0, std) per axis
    # terminal and event rewards
    step_penalty: float = 0.1  # paid on every step
    window_rewards: tuple[float, float, float] = (40.0, 80.0, 150.0)  # for passing window 1, 2, 3
    success_reward: float = 200.0  # on passing the last window (the episode ends)
    out_of_bounds_penalty: float = 50.0  # on leaving the box (the episode ends)
    missed_window_penalty: float = 50.0  # on crossing a plane outside its opening (the episode ends)
    timeout_penalty: float = 10.0  # on reaching max_steps (truncated)
    # environment terms (step 4 of the spec; not added on out-of-bounds steps)
    centering_coeff: float = 0.003  # x (|y - centre_y| + |z - centre_z|), subtracted (spec step 4)
    lateral_coeff: float = 0.02  # x (|vy| + |vz|), subtracted (spec step 4)
    # shaping terms (step 7 of the spec; added on every step)
    progress_coeff: float = 0.25  # x the step's progress toward the target plane, added (spec step 7)
    progress_clip: float = 0.4  # the progress term is clipped to +-this
    align_max: float = 0.3  # alignment term: align_max - align_coeff x offset, clipped to +-align_max
    align_coeff: float = 0.1  # x the offset from the centres in half-openings (the alignment term)
    stability_coeff: float = 0.02  # x (|vy| + |vz|), subtracted again in step 7 (as the reference run)
    corridor_bonus: float = 0.1  # added near the target plane inside its opening (spec step 7)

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
        _require(
            0 < self.entry_x and last < self.box,
            "entry_x",
            self.entry_x,
            f"such that all window planes lie inside (0, {self.box})",
        )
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
            raise ValueError(f"window size must lie in (0, {self.box}] (the box), got {w[bad].flatten()[0].item()!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def _require(ok: bool, name: str, value, rule: str) -> None:
    if not ok:
        refuse(name, value, rule)


def refuse(name: str, value, rule: str):
    """The one wording of a refused ``env.*`` value (the config validator's): ``env.NAME=VALUE is invalid: ...``."""
    _refuse(f"env.{name}", value, rule)


# ------------------------------------------------------------------------------------------------
# Array namespaces: the few primitives the task needs, for torch (batched) and numpy (one episode)
# ------------------------------------------------------------------------------------------------


class _TorchOps:
    """Batched torch: columns are ``[B]`` tensors, vectors ``[B, k]`` tensors; ``vmap`` applies the elementwise
    function to the whole tensor, so the kernels are the batched ones."""

    @staticmethod
    def constants(params: TaskParams) -> TaskParams:
        return params  # python floats: torch rounds a scalar operand to the tensor's float32

    @staticmethod
    def scalar(value: float) -> float:
        return value

    @staticmethod
    def clip(a, lo, hi):
        return a.clamp(lo, hi)

    where = staticmethod(torch.where)
    zeros_like = staticmethod(torch.zeros_like)
    full_like = staticmethod(torch.full_like)

    @staticmethod
    def logical_not(a):
        return ~a

    @staticmethod
    def vmap(fn, *vectors):
        return fn(*vectors)

    @staticmethod
    def any_outside(vector, lo, hi):
        """Per row: is any component < lo or > hi."""
        return ((vector < lo) | (vector > hi)).any(dim=-1)

    @staticmethod
    def unbind(vector):
        return vector.unbind(-1)

    @staticmethod
    def stack(columns):
        return torch.stack(tuple(columns), dim=-1)

    @staticmethod
    def concat(a, b):
        return torch.cat([a, b], dim=-1)

    @staticmethod
    def as_float(a):
        return a.to(torch.float32)

    @staticmethod
    def clamp_max(index, top: int):
        return index.clamp(max=top)

    @staticmethod
    def take(values: tuple, index):
        return torch.tensor(values, dtype=torch.float32, device=index.device)[index]

    @staticmethod
    def finite_or_zero(a):
        return a.nan_to_num(nan=0.0, posinf=0.0, neginf=0.0)

    @staticmethod
    def row(first, rest: tuple, like):
        """``[..., 1 + len(rest)]``: the column ``first`` followed by the constants ``rest``."""
        consts = torch.tensor((0.0, *rest), dtype=like.dtype, device=like.device)
        return torch.cat([first.unsqueeze(-1).to(like.dtype), consts[1:].expand(*first.shape, len(rest))], dim=-1)

    @staticmethod
    def const_row(values: tuple, like):
        return torch.tensor(values, dtype=like.dtype, device=like.device)

    @staticmethod
    def int_zeros(like):
        return torch.zeros(like.shape, dtype=torch.int64, device=like.device)

    @staticmethod
    def window_copy(window):
        return window.to(torch.float32).clone()


_F32: dict = {}


def _f32(value) -> np.float32:
    """``np.float32(value)``, memoised: for the task's few constants only (the hot path converts them often)."""
    out = _F32.get(value)
    if out is None:
        if len(_F32) > 4096:
            _F32.clear()
        out = _F32[value] = np.float32(value)
    return out


_NP_CONSTANTS: dict = {}
_ZERO32 = np.float32(0.0)
_ZERO64 = np.int64(0)
_ROWS: dict = {}


class _NumpyOps:
    """One episode in numpy: columns are ``np.float32`` / ``np.int64`` scalars (flags ``np.bool_``), vectors
    tuples of them. Scalar float32 arithmetic rounds like torch's float32 kernels (IEEE single precision, one
    rounding per operation) and every constant is an ``np.float32``, so results are bit-equal to the torch path.
    """

    @staticmethod
    def constants(params: TaskParams) -> SimpleNamespace:
        """The params' fields as ``np.float32`` (ints kept), built once per params object."""
        entry = _NP_CONSTANTS.get(id(params))
        if entry is None or entry[0] is not params:
            if len(_NP_CONSTANTS) > 64:
                _NP_CONSTANTS.clear()
            values = {f.name: _np_constant(getattr(params, f.name)) for f in fields(params)}
            values["corridor_reach"] = _f32(params.corridor_reach)  # as TaskParams' property, in float32
            entry = _NP_CONSTANTS[id(params)] = (params, SimpleNamespace(**values))
        return entry[1]

    scalar = staticmethod(_f32)

    @staticmethod
    def clip(a, lo, hi):
        return _f32(lo) if a < lo else _f32(hi) if a > hi else a

    @staticmethod
    def where(cond, a, b):
        return a if cond else b

    @staticmethod
    def zeros_like(a):
        return _ZERO32

    @staticmethod
    def full_like(a, value):
        return _f32(value) if isinstance(a, np.float32) else value

    @staticmethod
    def logical_not(a):
        return np.False_ if a else np.True_

    @staticmethod
    def vmap(fn, *vectors):
        return tuple(map(fn, *vectors))

    @staticmethod
    def any_outside(vector, lo, hi):
        return np.True_ if min(vector) < lo or max(vector) > hi else np.False_

    @staticmethod
    def unbind(vector):
        return tuple(vector)

    @staticmethod
    def stack(columns):
        return tuple(columns)

    @staticmethod
    def concat(a, b):
        return tuple(a) + tuple(b)

    @staticmethod
    def as_float(a):
        return _f32(a)

    @staticmethod
    def clamp_max(index, top: int):
        return index if index <= top else np.int64(top)

    @staticmethod
    def take(values: tuple, index):
        return _f32(values[index])

    @staticmethod
    def finite_or_zero(a):
        return a if math.isfinite(a) else _ZERO32

    @staticmethod
    def row(first, rest: tuple, like):
        return (first, *_NumpyOps.const_row(rest, like))

    @staticmethod
    def const_row(values: tuple, like):
        out = _ROWS.get(values)
        if out is None:
            if len(_ROWS) > 256:
                _ROWS.clear()
            out = _ROWS[values] = tuple(map(_f32, values))
        return out

    @staticmethod
    def int_zeros(like):
        return _ZERO64

    @staticmethod
    def window_copy(window):
        return tuple(np.float32(w) for w in window)


def _np_constant(value):
    if isinstance(value, tuple):
        return tuple(_f32(v) for v in value)
    return value if isinstance(value, int) else _f32(value)


def array_namespace(x):
    """The namespace for ``x``: batched torch for a tensor, one numpy episode for anything else."""
    return _TorchOps if isinstance(x, torch.Tensor) else _NumpyOps


# ------------------------------------------------------------------------------------------------
# The task, written once against ``xp``
# ------------------------------------------------------------------------------------------------


class TaskState(NamedTuple):
    """The full state of a batch of episodes (torch: leading dim = batch), or of one episode (numpy: ``pos``,
    ``vel`` and ``window`` tuples of ``np.float32``, the counters ``np.int64`` scalars)."""

    pos: torch.Tensor  # [B, 3] float32
    vel: torch.Tensor  # [B, 3] float32
    target: torch.Tensor  # [B] int64, index of the next window to pass (3 once all are passed)
    passed: torch.Tensor  # [B] int64, windows passed so far
    steps: torch.Tensor  # [B] int64
    window: torch.Tensor  # [B, 2] float32, (w, h) of this episode's openings
    body: torch.Tensor  # [B, k] float32, the body's own state beyond pos/vel ([B, 0] for the point mass; numpy: ())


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


def start_state(window, noise, params: TaskParams) -> TaskState:
    """:func:`reset_state` from given standard-normal ``noise`` ([B, 5]; or 5 ``np.float32`` and ``window`` =
    (w, h) for one numpy episode): a pure function (compilable)."""
    xp = array_namespace(noise)
    k = xp.constants(params)
    n = xp.unbind(noise)
    y = xp.clip(k.window_center_y + k.start_pos_std * n[0], 0.0, k.box)
    z = xp.clip(k.window_center_z + k.start_pos_std * n[1], 0.0, k.box)
    x = xp.full_like(y, xp.scalar(max(0.0, params.entry_x - params.start_offset)))
    vel = xp.stack(k.start_vel_std * v for v in n[2:5])
    zero = xp.int_zeros(y)
    # a copy: the caller's buffer (the env's next-episode window) must not alias the running episodes'
    return TaskState(xp.stack((x, y, z)), vel, zero, zero + 0, zero + 0, xp.window_copy(window), _no_body(xp, y))


def state_from_vector(vec, window) -> TaskState:
    """Episodes starting from given raw states ``[x, y, z, vx, vy, vz]`` ([B, 6]; or 6 ``np.float32``)."""
    xp = array_namespace(vec)
    cols = xp.unbind(vec.to(torch.float32) if xp is _TorchOps else vec)
    zero = xp.int_zeros(cols[0])
    body = _no_body(xp, cols[0])
    return TaskState(xp.stack(cols[:3]), xp.stack(cols[3:]), zero, zero + 0, zero + 0, xp.window_copy(window), body)


def _no_body(xp, column):
    """The point mass's body state: nothing beyond pos and vel (``[B, 0]``; ``()`` for one numpy episode)."""
    return column.new_zeros((*column.shape, 0)) if xp is _TorchOps else ()


def target_plane(target, params: TaskParams):
    """x of the current target plane, clamped to the last window once all are passed ([B] float32)."""
    xp = array_namespace(target)
    return _plane(xp, xp.constants(params), target)


def _plane(xp, k, target):
    return k.entry_x + k.corridor_length * xp.as_float(xp.clamp_max(target, NUM_WINDOWS - 1))


def inside_opening(y, z, window, params: TaskParams):
    """Edges count as inside. ``window`` is ``[B, 2]`` (torch) or (w, h)."""
    xp = array_namespace(y)
    return _inside(xp, xp.constants(params), y, z, window)


def _inside(xp, k, y, z, window):
    w, h = xp.unbind(window)
    half = xp.scalar(0.5)  # an np.float32 in numpy: NumPy 1 would promote np.float32 * 0.5 to float64
    return (abs(y - k.window_center_y) <= half * w) & (abs(z - k.window_center_z) <= half * h)


class Moved(NamedTuple):
    """What a body's :meth:`integrate` returns: the new position and velocity (task units, units/s), whether it
    left the box, its own new state (``TaskState.body``) and whether it crashed (``None``: a body that cannot)."""

    pos: torch.Tensor
    vel: torch.Tensor
    oob: torch.Tensor
    body: torch.Tensor
    crashed: torch.Tensor | None


class PointMass:
    """The paper's body (``spec/environment.md`` "State, action, dynamics"): a point mass that sets its own
    acceleration. Its state is the ``pos`` and ``vel`` of :class:`TaskState` (nothing of its own), its numbers the
    task's (``env.dt``, ``env.v_max``, ``env.action_bound``, the start's ``env.start_*``: every method is handed
    the env's :class:`TaskParams`), its action a 3-D acceleration.

    A body is this interface (the quadrotor, :class:`~uav_snn_rl.envs.quadrotor.Quadrotor`, has the same):
    ``name``, ``action_dim``, ``state_width``, ``extra_features``, ``can_crash``, :meth:`action_bound`,
    :meth:`control_dt`, :meth:`speed_limit`, :meth:`check_level`, :meth:`start`, :meth:`integrate`,
    :meth:`feature_scale`, :meth:`noise_std`, :meth:`features`; its reference controller is
    :data:`~uav_snn_rl.envs.bodies.REFERENCES`' entry. The track, rewards and events read only position and
    velocity."""

    name = "point_mass"
    action_dim = 3
    state_width = 0
    extra_features = 0  # observes nothing of itself beyond the track's features
    can_crash = False

    def __eq__(self, other):  # every point mass is the same body (torch.compile's guards, config checks)
        return type(other) is PointMass

    def __hash__(self):
        return hash(PointMass)

    def action_bound(self, params: TaskParams) -> float:
        """The bound the env clips the action to (and the tanh scaling reaches): ``env.action_bound``."""
        return params.action_bound

    def control_dt(self, params: TaskParams) -> float:
        """Seconds per decision (the gust's time step): ``env.dt``."""
        return params.dt

    def check_level(self, level) -> None:
        """Every level's observation suits it."""

    def speed_limit(self, params: TaskParams) -> float:
        """Its per-axis speed limit (the state spec's bound): ``env.v_max``."""
        return params.v_max

    def start(self, window, noise, params: TaskParams, entry=None) -> TaskState:
        """:func:`start_state`; ``entry`` (torch ``[B]``, a level's first plane) moves x0 to ``max(0, entry -
        start_offset)``."""
        fresh = start_state(window, noise, params)
        if entry is None:
            return fresh
        x0 = (entry - params.start_offset).clamp(min=0.0)  # the start is relative to the entry
        return fresh._replace(pos=torch.cat([x0.unsqueeze(-1), fresh.pos[:, 1:]], dim=-1))

    def integrate(self, xp, k, state: TaskState, action, disturbance=None) -> Moved:
        """Step 1 of the spec (clip the action, integrate) and step 3's test and clip back into the box.
        ``disturbance`` (task family only, torch ``[B, 3]``): an acceleration added to the clipped action (wind)."""
        if disturbance is None:
            vel = xp.vmap(
                lambda v, a: xp.clip(v + xp.clip(a, -k.action_bound, k.action_bound) * k.dt, -k.v_max, k.v_max),
                state.vel,
                action,
            )
        else:
            vel = (state.vel + (action.clamp(-k.action_bound, k.action_bound) + disturbance) * k.dt).clamp(
                -k.v_max, k.v_max
            )
        pos = xp.vmap(lambda q, v: q + v * k.dt, state.pos, vel)
        oob = xp.any_outside(pos, 0.0, k.box)
        pos = xp.vmap(lambda q: xp.clip(q, 0.0, k.box), pos)
        return Moved(pos, vel, oob, state.body, None)

    def feature_scale(self, target_scale: torch.Tensor) -> torch.Tensor:
        """What the observation divides the features by: the track's own scale (the point mass adds nothing)."""
        return target_scale

    def noise_std(self, ranges) -> None:
        """Std of the body's own sensors beyond position and velocity: none."""
        return None

    def features(self, state: TaskState, target: torch.Tensor, noise=None) -> torch.Tensor:
        """The observation's features: the track's target features as they are."""
        return target


POINT_MASS = PointMass()  # the paper's body; envs/bodies.py names it


def _shaping(xp, k, x_prev, x, misalign, lateral_speed, in_opening, plane_after):
    """Step 7 of the spec: progress, alignment, stability and corridor terms (summed in that order by the caller)."""
    progress = xp.clip(
        k.progress_coeff * (abs(plane_after - x_prev) - abs(plane_after - x)), -k.progress_clip, k.progress_clip
    )
    align = xp.clip(k.align_max - k.align_coeff * misalign, -k.align_max, k.align_max)
    stability = k.stability_coeff * lateral_speed
    in_corridor = (abs(x - plane_after) <= k.corridor_reach) & in_opening
    return progress, align, stability, k.corridor_bonus * in_corridor


def _ending(xp, steps, truncated, passed_now, missed, success, oob):
    """The step's event (priority follows the order in which the spec decides them)."""
    event = xp.full_like(steps, EVENT_NONE)
    event = xp.where(truncated, EVENT_TIMEOUT, event)
    event = xp.where(passed_now, EVENT_PASSED_WINDOW, event)
    event = xp.where(missed, EVENT_MISSED_WINDOW, event)
    event = xp.where(success, EVENT_SUCCESS, event)
    return xp.where(oob, EVENT_OUT_OF_BOUNDS, event)


class PaperGeometry:
    """The paper track's geometry: three planes, one square opening per plane centred at (cy, cz), no walls.
    A level's :class:`~uav_snn_rl.envs.layouts.LayoutGeometry` supplies the same hooks from per-row layouts."""

    walls = False
    openings_differ = False  # every plane's opening is the same: the step need not look it up again

    @staticmethod
    def observation(state, params: TaskParams, noise=None) -> dict:
        """The track's observation entries beyond the state's own (``target_x`` is the state's): none."""
        return {}

    @staticmethod
    def target_features(state: TaskState, params: TaskParams) -> torch.Tensor:
        """The paper track's target features in physical units, ``[xt - x, y - cy, z - cz, vx, vy, vz]`` (what a
        body that observes itself reads of the track; torch only)."""
        x, y, z = state.pos.unbind(-1)
        xt = target_plane(state.target, params)
        offsets = torch.stack([xt - x, y - params.window_center_y, z - params.window_center_z], -1)
        return torch.cat([offsets, state.vel], -1)

    @staticmethod
    def plane(xp, k, target):
        return _plane(xp, k, target)

    @staticmethod
    def num_planes(xp, k):
        return NUM_WINDOWS

    @staticmethod
    def stage_reward(xp, k, target):
        return xp.take(k.window_rewards, xp.clamp_max(target, NUM_WINDOWS - 1))

    @staticmethod
    def opening(xp, k, state, target, y, z):
        """(centre y, centre z, half width, half height) of the opening of plane ``target`` nearest (y, z)."""
        w, h = xp.unbind(state.window)
        return k.window_center_y, k.window_center_z, xp.scalar(0.5) * w, xp.scalar(0.5) * h  # see _inside

    @staticmethod
    def inside_plane(xp, k, state, target, dy, dz, half_w, half_h, y, z):
        """Is (y, z) inside an opening of plane ``target`` (edges count as inside); ``dy, dz, half_*`` are
        those of :meth:`opening`'s opening, which in the paper task is the only one."""
        return (dy <= half_w) & (dz <= half_h)


def step(state: TaskState, action, params: TaskParams, geometry=None, disturbance=None, body=POINT_MASS) -> StepOutcome:
    """One step of every episode in the batch, exactly as the spec's "One step, in order".

    Torch: ``action`` is ``[B, 3]``. Numpy (one episode): 3 ``np.float32``; the outcome's fields are scalars.
    ``geometry`` (None: the paper task's) and ``disturbance`` (an acceleration added to the action) are the task
    family's hooks (torch only; ``docs/task.md``): walls end an episode with ``EVENT_HIT_WALL``; ``body`` moves."""
    xp = array_namespace(state.steps)
    k = xp.constants(params)
    geo = PAPER_GEOMETRY if geometry is None else geometry
    x_prev = xp.unbind(state.pos)[0]
    # 1. count, clip, integrate
    steps = state.steps + 1
    pos, vel, oob, body_state, crashed = _moved(xp, k, state, action, disturbance, body)
    # 2. base step penalty
    reward = xp.full_like(x_prev, -k.step_penalty)
    # 3. out of bounds: penalty, clip back into the box (in _integrate), terminate; no environment terms
    x, y, z = xp.unbind(pos)
    reward = reward - k.out_of_bounds_penalty * oob
    # 4. environment terms (against the target opening before the step)
    _, vy, vz = xp.unbind(vel)
    lateral_speed = abs(vy) + abs(vz)
    cy, cz, half_w, half_h = geo.opening(xp, k, state, state.target, y, z)
    dy, dz = abs(y - cy), abs(z - cz)
    env_terms = k.centering_coeff * (dy + dz)
    env_terms = env_terms + k.lateral_coeff * lateral_speed
    reward = reward - xp.where(oob, xp.zeros_like(env_terms), env_terms)
    # 5. window logic against the current target plane
    plane = geo.plane(xp, k, state.target)
    crossed = (x_prev < plane) & (x >= plane) & xp.logical_not(oob)
    inside = geo.inside_plane(xp, k, state, state.target, dy, dz, half_w, half_h, y, z)
    passed_now = crossed & inside
    missed = crossed & xp.logical_not(inside)
    stage_reward = geo.stage_reward(xp, k, state.target)
    passed = state.passed + passed_now
    target = state.target + passed_now
    success = passed_now & (passed >= geo.num_planes(xp, k))
    reward = reward + xp.where(passed_now, stage_reward, xp.zeros_like(stage_reward))
    reward = reward + k.success_reward * success - k.missed_window_penalty * missed
    terminated = oob | missed | success
    hit_wall = None
    if geo.walls:  # 5b. walls of the corridor the UAV is in (after step 5's target), task family only
        hit_wall = geo.hit_wall(state, target, y, z) & xp.logical_not(terminated)
        reward = reward - geo.hit_wall_penalty * hit_wall
        terminated = terminated | hit_wall
    # 6. timeout: truncated; no penalty when a window was passed on that very step
    truncated = (steps >= k.max_steps) & xp.logical_not(terminated)
    reward = reward - k.timeout_penalty * (truncated & xp.logical_not(passed_now))
    # 7. shaping terms, on every step, against the target as it is after step 5
    if geo.openings_differ:  # the family's next opening may differ from the one just crossed
        cy, cz, half_w, half_h = geo.opening(xp, k, state, target, y, z)
        dy, dz = abs(y - cy), abs(z - cz)
        inside = geo.inside_plane(xp, k, state, target, dy, dz, half_w, half_h, y, z)
    misalign = dy / half_w + dz / half_h
    plane_after = geo.plane(xp, k, target)
    progress, align, stability, corridor = _shaping(xp, k, x_prev, x, misalign, lateral_speed, inside, plane_after)
    reward = reward + progress + align - stability + corridor
    event = _with_body_events(xp, _ending(xp, steps, truncated, passed_now, missed, success, oob), hit_wall, crashed)
    new = TaskState(pos, vel, target, passed, steps, state.window, body_state)
    return StepOutcome(new, reward, terminated, truncated, event)


PAPER_GEOMETRY = PaperGeometry()


def _moved(xp, k, state, action, disturbance, body):
    """Step 1's integration by the body: ``(pos, vel, oob, body state, crashed or None)``. A body with its own
    state (the quadrotor) also reports crashes, which end the episode as leaving the box does (its penalty, no
    other term)."""
    moved = body.integrate(xp, k, state, action.to(torch.float32) if xp is _TorchOps else action, disturbance)
    oob = moved.oob if moved.crashed is None else moved.oob | moved.crashed
    return moved.pos, moved.vel, oob, moved.body, moved.crashed


def _with_body_events(xp, event, hit_wall, crashed):
    """The family's wall hit and the quadrotor's crash override the paper's event codes (None: not on this task)."""
    if hit_wall is not None:
        event = xp.where(hit_wall, EVENT_HIT_WALL, event)
    if crashed is not None:
        event = xp.where(crashed, EVENT_CRASHED, event)
    return event


def ending_event(event, truncated):
    """The event an episode *ended* with: a timeout on which a window was passed still ended by timeout."""
    return array_namespace(event).where(truncated & (event == EVENT_PASSED_WINDOW), EVENT_TIMEOUT, event)


def step_event(ending, truncated, passed_now):
    """The inverse of :func:`ending_event`: the step's own event (spec step 6: ``passed_window`` on a
    timeout step on which a window was passed) from the ending event the TorchRL env reports."""
    xp = array_namespace(ending)
    return xp.where(truncated & passed_now & (ending == EVENT_TIMEOUT), EVENT_PASSED_WINDOW, ending)


def normalized_observation(state: TaskState, params: TaskParams):
    """The spec's task-relative 6-D observation ([B, 6]; or 6 ``np.float32``), clipped to [-5, 5], non-finite -> 0."""
    xp = array_namespace(state.steps)
    return observation_from_raw(xp.concat(state.pos, state.vel), _plane(xp, xp.constants(params), state.target), params)


def observation_from_raw(raw, plane, params: TaskParams):
    """Same as :func:`normalized_observation`, from a raw state ``[..., 6]`` and target plane ``[...]``."""
    # One vectorised pass over the 6 columns in torch (a handful of kernels instead of one per column).
    # -(x - xt) is bit-equal to (xt - x), and (v - 0) to v, so this is exactly the per-column formula.
    xp = array_namespace(raw)
    center = xp.row(plane, (params.window_center_y, params.window_center_z, 0.0, 0.0, 0.0), raw)
    sign = xp.const_row((-1.0, 1.0, 1.0, 1.0, 1.0, 1.0), raw)
    scale = xp.const_row((params.box,) * 3 + (params.v_max,) * 3, raw)
    return xp.vmap(lambda r, c, s, q: xp.clip(xp.finite_or_zero((r - c) * s / q), -5.0, 5.0), raw, center, sign, scale)


def normalize_features(features: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """A level's observation from its features (docs/task.md): ``features / scale``, non-finite -> 0, clipped to
    [-5, 5] (torch only)."""
    return (features / scale).nan_to_num(nan=0.0, posinf=0.0, neginf=0.0).clamp(-5.0, 5.0)


def check_action(action: torch.Tensor, batch: int, dim: int = 3) -> None:
    """A wrong shape or a non-finite action is a ValueError naming it, never a silent wrong state."""
    if tuple(action.shape) != (batch, dim):
        raise ValueError(f"action must have shape ({batch}, {dim}), got {tuple(action.shape)}")
    finite = torch.isfinite(action)
    if not bool(finite.all()):
        bad = action[~finite][0].item()
        raise ValueError(f"action must be finite, got {bad!r} in {action[~finite.all(-1)][0].tolist()}")
