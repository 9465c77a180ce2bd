"""`UAVWindow-v0`: the gymnasium view of the one env, one contract on every track and body.

Two adapters keep it (``docs/design.md`` "Gymnasium env": the keywords, the reset options and the ``info``
table): :class:`UAVTaskGymEnv`, one row of the TorchRL env (:class:`~uav_snn_rl.envs.torchrl_env.UAVWindowEnv`
with ``num_envs=1``, stepped by ``step_outputs``) for any track and body, and :class:`UAVWindowGymEnv`, the
paper task's point mass on numpy float32 scalars (:mod:`uav_snn_rl.envs.dynamics` is written once against an
array namespace; no tensor dispatch per step, bit-equal to the TorchRL env: ``tests/test_gym_adapter.py``), which
``gym.make`` picks for that case because it steps 5-26x faster (``docs/performance.md``, "The gymnasium
adapter's numpy twin"). ``backend="torch"`` flies the paper point mass on the TorchRL row too.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import gymnasium as gym
import numpy as np
import torch

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.bodies import action_bound_of, body_of
from uav_snn_rl.envs.refusals import refuse
from uav_snn_rl.envs.tasks import check_range_set

RESET_OPTIONS = ("state", "window_size", "layout")
DEFAULT_RANGES = "train"  # where an agent learns (as UAVWindowEnv and make_env); uav-snn-eval's default is heldout
BACKENDS = ("auto", "numpy", "torch")
TORCH_OPTIONS = ("compile_transition",)  # UAVWindowEnv options the torch adapter passes on (besides TaskParams)
# every info of every reset and step, every track and body: key -> (numpy dtype, shape); docs/design.md's table
INFO_SPEC = {
    "passed_windows": (np.int64, ()),
    "event": (np.int64, ()),
    "window_size": (np.float64, ()),
    "steps": (np.int64, ()),
    "success": (np.bool_, ()),
    "state": (np.float32, (6,)),
}
POINT_MASS = dynamics.POINT_MASS  # the default body: the hot path calls dynamics.step without the keyword


def make_gym_env(task=None, body: str | None = None, backend: str = "auto", env_spec=None, **kwargs) -> gym.Env:
    """``gymnasium.make("UAVWindow-v0", ...)``'s entry point. ``task`` None or ``"paper"`` (the paper track) or a
    level of the task family; ``body`` any of ``envs/bodies.py`` (None: the point mass); ``backend``: ``"auto"``
    steps the paper task's point mass on numpy (:class:`UAVWindowGymEnv`) and everything else on the TorchRL row
    (:class:`UAVTaskGymEnv`), ``"torch"`` everything on the TorchRL row, ``"numpy"`` only the paper point mass.
    ``env_spec``: an :class:`~uav_snn_rl.envs.spec.EnvSpec` (e.g. a checkpoint's, ``EnvSpec.from_checkpoint``)
    in place of ``task``, ``body``, ``ranges``, ``window_size`` and the physics keywords; its training-only
    options (failure replay, edge draws, the privileged entry) are not the agent's view and are left out."""
    from uav_snn_rl.envs.tasks import is_paper, task_from

    if env_spec is not None:
        task, body, kwargs = _spec_keywords(env_spec, task, body, kwargs)
    body = POINT_MASS.name if body is None else body
    if backend not in BACKENDS:
        refuse("backend", backend, f"one of {', '.join(BACKENDS)}")
    kind = body_of(body)
    numpy_case = kind is POINT_MASS and (task is None or is_paper(task if isinstance(task, str) else task_from(task)))
    if backend == "numpy" and not numpy_case:
        rule = f"torch or auto with task={task!r}, body={kind.name!r} (the numpy twin flies the paper point mass only)"
        refuse("backend", "numpy", rule)
    if numpy_case and backend != "torch":
        return UAVWindowGymEnv(body=body, **kwargs)
    return UAVTaskGymEnv(task=task, body=body, **kwargs)


def _spec_keywords(spec, task, body, kwargs: dict) -> tuple:
    """``(task, body, keywords)`` of an :class:`~uav_snn_rl.envs.spec.EnvSpec`; the same settings given beside it
    are refused in one line (one source for each)."""
    from uav_snn_rl.envs.spec import EnvSpec

    if not isinstance(spec, EnvSpec):
        raise TypeError(f"env_spec must be an EnvSpec (uav_snn_rl.envs.EnvSpec), got {type(spec).__name__}")
    fields = {f.name for f in dataclasses.fields(dynamics.TaskParams)}
    given = [k for k in ("ranges", "window_size", *sorted(fields)) if k in kwargs]
    given = (["task"] if task is not None else []) + (["body"] if body is not None else []) + given
    if given:
        raise ValueError(f"env_spec= sets {given[0]} already: change it on the EnvSpec (EnvSpec.overridden)")
    default = dynamics.TaskParams()
    physics = {k: getattr(spec.params, k) for k in fields if getattr(spec.params, k) != getattr(default, k)}
    return spec.task, spec.body, {**kwargs, **physics, "ranges": spec.ranges, "window_size": spec.window_size}


class _Contract(gym.Env):
    """What both adapters share: the keywords' checks, ``info`` (:data:`INFO_SPEC`), the reset options, render."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def _setup(self, render_mode, render_size, ranges, normalize_obs) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        check_range_set(ranges)
        if not isinstance(normalize_obs, (bool, np.bool_)):
            raise ValueError(f"normalize_obs must be True or False, got {normalize_obs!r}")
        self.render_mode, self.render_size = render_mode, _check_size(render_size)
        self.ranges, self.normalize_obs = ranges, bool(normalize_obs)
        self._path: list[tuple[float, float, float]] = []
        self._renderer = None

    @staticmethod
    def _options(options, level: bool) -> dict:
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: {', '.join(map(repr, RESET_OPTIONS))}")
        if "layout" in options and not level:
            raise ValueError("options['layout'] needs a level of the task family (task=...); the paper track is fixed")
        return options

    def _info(self, passed, event, steps, success, state: np.ndarray) -> dict:
        """The info of :data:`INFO_SPEC`; ``state`` a fresh float32 ``(6,)`` array (the info keeps it)."""
        return {
            "passed_windows": np.int64(passed),
            "event": np.int64(event),
            "window_size": np.float64(self.window_size),
            "steps": np.int64(steps),
            "success": np.bool_(success),
            "state": state,
        }

    def _moved(self, pos) -> None:
        if self.render_mode is not None:
            self._path.append(tuple(float(v) for v in pos))

    @property
    def layout(self) -> list[dict] | None:
        """The running episode's track in the yaml form of ``docs/task.md`` (None on the paper track)."""
        return None

    @property
    def env_spec(self):
        """The :class:`~uav_snn_rl.envs.spec.EnvSpec` flown (physics, level, body, ranges, the opening size now)."""
        from uav_snn_rl.envs.spec import EnvSpec

        return EnvSpec(self.params, self.task, self.body.name, self.ranges, self.window_size)

    def render(self):
        """The current frame (``render_mode="rgb_array"``: ``[H, W, 3]`` uint8 of the box, the planes and their
        openings, the flight so far), else None as gymnasium expects."""
        if self.render_mode is None:
            return None
        from uav_snn_rl.envs.render import FrameRenderer

        track, spec = self.layout, self.env_spec
        if self._renderer is None or not self._renderer.matches(spec, self.render_size, track):
            self.close()
            self._renderer = FrameRenderer(spec, self.render_size, track)
        return self._renderer.frame(self._path)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class UAVWindowGymEnv(_Contract):
    """The paper task's point mass on numpy float32 scalars (what ``gym.make("UAVWindow-v0")`` builds).

    Observation: the raw state ``[x, y, z, vx, vy, vz]`` (float32); ``normalize_obs=True``: the agent's 6-D
    normalised observation. Action: acceleration (clipped to +-action_bound by the env). Keywords, reset options
    and ``info``: the contract of ``docs/design.md`` ("Gymnasium env"); ``ranges`` is checked, and both are the
    paper's one layout; ``reset(options={"layout": ...})`` is refused (the paper track is fixed).
    """

    def __init__(
        self,
        window_size: float = dynamics.FINAL_WINDOW_SIZE,
        normalize_obs: bool = False,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 360),
        body: str = POINT_MASS.name,
        ranges: str = DEFAULT_RANGES,
        **overrides,
    ):
        if body_of(body) is not POINT_MASS:
            raise ValueError(f"body={body!r} runs on the TorchRL env: gymnasium.make('UAVWindow-v0', body={body!r})")
        self._setup(render_mode, render_size, ranges, normalize_obs)
        _check_keywords(overrides, ())
        self.params = dataclasses.replace(dynamics.TaskParams(), **overrides) if overrides else dynamics.TaskParams()
        self.params.check_window_size(window_size)
        self.window_size, self.task, self.body = float(window_size), None, POINT_MASS
        p = self.params
        if self.normalize_obs:
            self.observation_space = gym.spaces.Box(-5.0, 5.0, shape=(6,), dtype=np.float32)
        else:
            low = np.array([0, 0, 0, -p.v_max, -p.v_max, -p.v_max], dtype=np.float32)
            high = np.array([p.box, p.box, p.box, p.v_max, p.v_max, p.v_max], dtype=np.float32)
            self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-p.action_bound, p.action_bound, shape=(3,), dtype=np.float32)
        self._gen = torch.Generator()  # the start noise stream (the same starts per seed as the TorchRL env)
        self._gen.manual_seed(int(np.random.SeedSequence().generate_state(1)[0]))
        self._state: dynamics.TaskState | None = None
        self._done = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._gen.manual_seed(int(seed))
        options = self._options(options, level=False)
        if "window_size" in options:
            self.params.check_window_size(options["window_size"])
            self.window_size = float(options["window_size"])
        window = (self.window_size, self.window_size)
        if "state" in options:
            self._state = dynamics.state_from_vector(_start_vector(options["state"]), window)
        else:
            noise = torch.randn((1, 5), generator=self._gen, dtype=torch.float32)[0].numpy()
            self._state = dynamics.start_state(window, tuple(noise), self.params)
        self._done = False
        s = self._state
        self._path = [tuple(map(float, s.pos))]
        raw = np.array(s.pos + s.vel, dtype=np.float32)
        return self._obs(raw), self._info(s.passed, dynamics.EVENT_NONE, s.steps, False, raw)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        out = dynamics.step(self._state, _action(action), self.params)
        s = self._state = out.state
        terminated, truncated = bool(out.terminated), bool(out.truncated)
        self._done = terminated or truncated
        raw = np.array(s.pos + s.vel, dtype=np.float32)
        info = self._info(s.passed, out.event, s.steps, out.event == dynamics.EVENT_SUCCESS, raw)
        self._moved(s.pos)
        return self._obs(raw), float(out.reward), terminated, truncated, info

    def _obs(self, raw: np.ndarray) -> np.ndarray:
        if self.normalize_obs:
            return np.array(dynamics.normalized_observation(self._state, self.params), dtype=np.float32)
        return raw.copy()  # the info's state is its own array


class UAVTaskGymEnv(_Contract):
    """One row of the TorchRL env (``UAVWindowEnv(num_envs=1)``, the same step) on any track and body.

    Observation: ``normalize_obs=True`` is exactly the TorchRL agent's ``"observation"`` (a level's or a body's
    features normalised, noisy when the level adds sensor noise; the paper point mass's 6-D view);
    ``normalize_obs=False`` (the default, as on the paper task) the same in physical units: the features times
    their scale (lengths as the box's, speeds as v_max's), the raw state for the paper point mass. Action: the
    body's (acceleration clipped to +-action_bound; a quadrotor's CTBR command in [-1, 1]^4). Keywords, reset
    options (``"layout"``: a level's track, the yaml form of ``docs/task.md``, for that episode) and ``info``:
    ``docs/design.md`` ("Gymnasium env"). :attr:`layout` is the running episode's track.
    """

    def __init__(
        self,
        task=None,
        body: str = POINT_MASS.name,
        ranges: str = DEFAULT_RANGES,
        normalize_obs: bool = False,
        window_size: float = dynamics.FINAL_WINDOW_SIZE,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 360),
        **overrides,
    ):
        from uav_snn_rl.envs.torchrl_env import UAVWindowEnv

        self._setup(render_mode, render_size, ranges, normalize_obs)
        _check_keywords(overrides, TORCH_OPTIONS)
        seed = int(np.random.SeedSequence().generate_state(1)[0])
        env = UAVWindowEnv(1, "cpu", window_size, seed, task=task, ranges=ranges, body=body, **overrides)
        self._env, self.task, self.params, self.body = env, env.task, env.params, env.body
        self.window_size = float(window_size)
        self._features = "features" in env.observation_spec.keys()
        self._scale = env.scale_vector if self._features else None
        self._dim = env.body.action_dim
        p = self.params
        if not self._features:  # the paper point mass: the numpy adapter's spaces
            low = np.array([0, 0, 0, -p.v_max, -p.v_max, -p.v_max], dtype=np.float32)
            high = np.array([p.box, p.box, p.box, p.v_max, p.v_max, p.v_max], dtype=np.float32)
        else:
            high = np.full(self._scale.shape[-1], 5.0, dtype=np.float32) * self._scale.numpy()
            low = -high
        if self.normalize_obs:
            low, high = np.full_like(low, -5.0), np.full_like(high, 5.0)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        b = action_bound_of(env.body, p)
        self.action_space = gym.spaces.Box(-b, b, shape=(self._dim,), dtype=np.float32)
        self._done, self._started, self._passed = False, False, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(int(seed))
        options = self._options(options, level=self.task is not None)
        if "window_size" in options:
            self._env.set_window_size(float(options["window_size"]))  # checked there, one line
            self.window_size = float(options["window_size"])
        state = None
        if "state" in options:
            state = torch.tensor(_start_vector(options["state"]), dtype=torch.float32).unsqueeze(0)
        out = self._env.reset_all(layout=options.get("layout"), state=state)
        self._passed = 0
        self._done, self._started = False, True
        self._path = [tuple(float(v) for v in out["state"][0, :3])]
        return self._obs(out), self._info_of(out, int(out["event"]))

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        a = torch.tensor(_action(action) if self._dim == 3 else _action_of(action, self._dim)).unsqueeze(0)
        out = self._env.step_outputs(a)
        terminated, truncated = bool(out["terminated"]), bool(out["truncated"])
        self._done = terminated or truncated
        passed, self._passed = self._passed, int(out["passed_windows"])
        # the step's event, as the numpy adapter's (spec step 6), not the TorchRL env's ending event
        event = dynamics.step_event(int(out["event"]), truncated, self._passed > passed)
        self._moved(out["state"][0, :3])
        return self._obs(out), float(out["reward"]), terminated, truncated, self._info_of(out, event)

    @property
    def layout(self) -> list[dict] | None:
        from uav_snn_rl.envs.layouts import layout_as_track

        return None if self._env.layout is None or not self._started else layout_as_track(self._env.layout, 0)

    def _info_of(self, out, event) -> dict:
        state = out["state"][0].numpy().copy()
        return self._info(int(out["passed_windows"]), event, int(out["step_count"]), bool(out["success"]), state)

    def _obs(self, out) -> np.ndarray:
        if not self._features:
            raw = out["state"]
            vec = dynamics.observation_from_raw(raw, out["target_x"][:, 0], self.params) if self.normalize_obs else raw
            return vec[0].numpy().astype(np.float32)
        obs = dynamics.normalize_features(out["features"][0], self._scale)
        return (obs if self.normalize_obs else obs * self._scale).numpy().astype(np.float32)


def _check_keywords(overrides: dict, options: tuple) -> None:
    """Every keyword the adapters do not name must be a TaskParams field (or one of ``options``); anything else
    is Python's TypeError for an unknown keyword, in one line (TorchRL's ``GymEnv`` reads that wording)."""
    fields = {f.name for f in dataclasses.fields(dynamics.TaskParams)}
    unknown = sorted(set(overrides) - fields - set(options))
    if unknown:
        raise TypeError(
            f"UAVWindow-v0 got an unexpected keyword argument {unknown[0]!r}: its keywords are task, body, backend, "
            "ranges, normalize_obs, window_size, render_mode, render_size and the TaskParams fields"
        )


def _action(action) -> tuple:
    """The action as 3 ``np.float32``; a wrong shape or a non-finite value is a ValueError naming it."""
    a = np.asarray(action, dtype=np.float32)
    if a.shape != (3,):
        if a.shape != (1, 3):
            raise ValueError(f"action must have shape (3,), got {a.shape}")
        a = a[0]
    a0, a1, a2 = a[0], a[1], a[2]
    if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2)):
        bad = next(v for v in (a0, a1, a2) if not math.isfinite(v))
        raise ValueError(f"action must be finite, got {float(bad)!r} in {a.tolist()}")
    return a0, a1, a2


def _action_of(action, dim: int) -> np.ndarray:
    """The action as ``dim`` float32 values (a body's own width); a wrong shape or a non-finite value is refused."""
    a = np.asarray(action, dtype=np.float32).reshape(-1) if np.ndim(action) == 2 else np.asarray(action, np.float32)
    if a.shape != (dim,):
        raise ValueError(f"action must have shape ({dim},), got {np.shape(action)}")
    if not bool(np.isfinite(a).all()):
        raise ValueError(f"action must be finite, got {float(a[~np.isfinite(a)][0])!r} in {a.tolist()}")
    return a


def _start_vector(state) -> tuple:
    vec = np.asarray(state, dtype=np.float32).reshape(-1)
    if vec.shape != (6,) or not bool(np.isfinite(vec).all()):
        raise ValueError(f"options['state'] must be 6 finite floats [x, y, z, vx, vy, vz], got {state!r}")
    return tuple(vec)


def _check_size(size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"render_size must be (width, height) in pixels, got {size!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"render_size must be (width, height) within 16..4096 pixels, got {size!r}")
    return w, h
