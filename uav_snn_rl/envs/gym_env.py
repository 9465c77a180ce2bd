"""`UAVWindow-v0`: a gymnasium adapter running the task's own functions on one numpy episode.

:mod:`uav_snn_rl.envs.dynamics` is written once against an array namespace; here it runs on numpy float32
scalars (no tensor dispatch per step), bit-equal to the batched TorchRL env (``tests/test_gym_adapter.py``).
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

RESET_OPTIONS = ("state", "window_size")
POINT_MASS = dynamics.POINT_MASS  # the default body: the hot path calls dynamics.step without the keyword


class UAVWindowGymEnv(gym.Env):
    """Gymnasium view of the task: observation = raw state ``[x, y, z, vx, vy, vz]`` (float32), action =
    acceleration (clipped to +-action_bound by the env). ``normalize_obs=True`` gives the agent's 6-D
    normalised observation instead. ``reset(options={"state": [6 floats], "window_size": w})`` starts from a
    given state / opening size. ``info``: ``passed_windows``, ``event`` (the step's event as the TorchRL env's
    code: ``EVENT_NAMES[info["event"]]`` is the spec's name, ``"none"`` for 0), ``window_size``, ``steps``, and
    on the last step ``success``; all numpy scalars of fixed dtypes, so TorchRL's ``GymEnv`` (its info readers,
    ``num_envs=N``) reads them.

    ``render_mode="rgb_array"``: :meth:`render` returns a ``[H, W, 3]`` uint8 frame (``render_size`` = (W, H))
    of the box, the window planes with their openings and the flight so far (matplotlib, no screen needed).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        window_size: float = dynamics.FINAL_WINDOW_SIZE,
        normalize_obs: bool = False,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 360),
        body: str = dynamics.PointMass.name,
        **overrides,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.body = body_of(body)  # the TorchRL env's body part (numpy scalars here)
        if self.body is not POINT_MASS:
            raise ValueError(f"body={body!r} runs on the TorchRL env: gymnasium.make('UAVWindow-v0', body={body!r})")
        self.render_size = _check_size(render_size)
        self.params = dataclasses.replace(dynamics.TaskParams(), **overrides) if overrides else dynamics.TaskParams()
        self.params.check_window_size(window_size)
        self.window_size = float(window_size)
        self.normalize_obs = bool(normalize_obs)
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
        self._path: list[tuple[float, float, float]] = []
        self._renderer = None

    # ------------------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._gen.manual_seed(int(seed))
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: 'state', 'window_size'")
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
        self._path = [tuple(map(float, self._state.pos))]
        return self._obs(), self._info(dynamics.EVENT_NONE)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        state, act = self._state, _action(action)
        out = (
            dynamics.step(state, act, self.params)
            if self.body is POINT_MASS
            else dynamics.step(state, act, self.params, body=self.body)
        )
        self._state = out.state
        terminated, truncated = bool(out.terminated), bool(out.truncated)
        self._done = terminated or truncated
        info = self._info(out.event)
        if self._done:
            info["success"] = np.bool_(out.event == dynamics.EVENT_SUCCESS)
        if self.render_mode is not None:
            self._path.append(tuple(map(float, out.state.pos)))
        return self._obs(), float(out.reward), terminated, truncated, info

    def render(self):
        """The current frame (``render_mode="rgb_array"``), else None as gymnasium expects."""
        if self.render_mode is None:
            return None
        from uav_snn_rl.envs.render import FrameRenderer

        if self._renderer is None or not self._renderer.matches(self.params, self.window_size, self.render_size):
            self._renderer = FrameRenderer(self.params, self.window_size, self.render_size)
        return self._renderer.frame(self._path)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ----------------------------------------------------------------------------------------- helpers
    def _obs(self) -> np.ndarray:
        s = self._state
        vec = dynamics.normalized_observation(s, self.params) if self.normalize_obs else s.pos + s.vel
        return np.array(vec, dtype=np.float32)

    def _info(self, event: int) -> dict:
        s = self._state
        return {
            "passed_windows": np.int64(s.passed),
            "event": np.int64(event),
            "window_size": np.float64(self.window_size),
            "steps": np.int64(s.steps),
        }


def make_gym_env(task=None, **kwargs) -> gym.Env:
    """``gymnasium.make("UAVWindow-v0", task=..., body=...)``'s entry point: the paper task (numpy fast path) for
    ``task`` None or "paper", else :class:`UAVTaskGymEnv` for that level of the task family; a body other than
    the point mass (``body="quadrotor"``) flies :class:`UAVTaskGymEnv` on every track, the paper's too."""
    from uav_snn_rl.envs.tasks import PAPER, is_paper, task_from

    body = body_of(kwargs.get("body", POINT_MASS.name))
    paper = task is None or is_paper(task if isinstance(task, str) else task_from(task))
    if paper and body is POINT_MASS:
        return UAVWindowGymEnv(**kwargs)
    return UAVTaskGymEnv(task=PAPER if task is None else task, **kwargs)


class UAVTaskGymEnv(gym.Env):
    """Gymnasium view of a task-family level (``docs/task.md``): one row of :class:`UAVTaskEnv` (the same step).

    Observation: the agent's normalised observation, exactly the TorchRL env's ``"observation"`` (the
    level's features, noisy when the level adds sensor noise); ``normalize_obs=False``: the same observation in
    physical units (times the features' scale: lengths as the box's, speeds as v_max's). Action: acceleration
    (clipped to
    +-action_bound by the env). ``reset(options={"layout": TRACK})`` flies the given track (the yaml form of
    ``docs/task.md``, checked first) in that episode; ``"state"`` starts from a given raw state.
    ``info``: as ``UAVWindow-v0``'s, plus ``state`` (the true raw state); at reset also ``layout`` (the
    episode's track; not on the paper track). ``body="quadrotor"``: its features and its CTBR command in [-1, 1]^4,
    on the paper track too.
    """

    metadata: ClassVar[dict] = {"render_modes": [], "render_fps": 10}
    RESET_OPTIONS = ("layout", "state")

    def __init__(self, task="offsets", ranges: str = "train", normalize_obs: bool = True, **overrides):
        from uav_snn_rl.envs.torchrl_env import UAVTaskEnv

        self._env = UAVTaskEnv(num_envs=1, task=task, ranges=ranges, seed=0, **overrides)
        self.task, self.params = self._env.task, self._env.params
        self._dim = self._env.body.action_dim
        self.normalize_obs = bool(normalize_obs)
        n = self._env.observation_spec["features"].shape[-1]
        self._scale = self._env.scale_vector
        bound = np.full(n, 5.0, dtype=np.float32) * (1.0 if self.normalize_obs else self._scale.numpy())
        self.observation_space = gym.spaces.Box(-bound, bound, dtype=np.float32)
        b = action_bound_of(self._env.body, self.params)
        self.action_space = gym.spaces.Box(-b, b, shape=(self._dim,), dtype=np.float32)
        self._done, self._started, self._passed = False, False, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from uav_snn_rl.envs.layouts import layout_as_track

        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(int(seed))
        options = dict(options or {})
        unknown = set(options) - set(self.RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: 'layout', 'state'")
        state = None
        if "state" in options:
            state = torch.tensor(_start_vector(options["state"]), dtype=torch.float32).unsqueeze(0)
        out = self._env.reset_all(layout=options.get("layout"), state=state)
        self._passed = 0
        self._done, self._started = False, True
        info = self._info(out)
        if self._env.layout is not None:
            info["layout"] = layout_as_track(self._env.layout, 0)
        return self._obs(out), info

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        a = torch.tensor(_action(action) if self._dim == 3 else _action_of(action, self._dim)).unsqueeze(0)
        out = self._env.step_outputs(a)
        terminated, truncated = bool(out["terminated"]), bool(out["truncated"])
        self._done = terminated or truncated
        info = self._info(out)
        passed, self._passed = self._passed, int(out["passed_windows"])
        # the step's event, as UAVWindow-v0's (spec step 6), not the TorchRL env's ending event
        info["event"] = np.int64(dynamics.step_event(int(out["event"]), truncated, self._passed > passed))
        if self._done:
            info["success"] = np.bool_(out["success"])
        return self._obs(out), float(out["reward"]), terminated, truncated, info

    def _obs(self, out) -> np.ndarray:
        obs = dynamics.normalize_features(out["features"][0], self._scale)
        return (obs if self.normalize_obs else obs * self._scale).numpy().astype(np.float32)

    def _info(self, out) -> dict:
        return {
            "passed_windows": np.int64(out["passed_windows"]),
            "event": np.int64(out["event"]),
            "steps": np.int64(out["step_count"]),
            "state": out["state"][0].numpy().copy(),
        }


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
