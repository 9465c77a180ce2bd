"""`UAVWindow-v0`: a thin gymnasium adapter over the same tensor functions (a batch of one)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import torch

from uav_snn_rl.envs import dynamics as D


class UAVWindowGymEnv(gym.Env):
    """Gymnasium view of the task: observation = raw state ``[x, y, z, vx, vy, vz]`` (float32), action =
    acceleration (clipped to +-action_bound by the env). ``normalize_obs=True`` gives the agent's 6-D
    normalised observation instead. ``reset(options={"state": [6 floats], "window_size": w})`` starts from a
    given state / opening size. ``info``: ``passed_windows``, ``event`` (None or the spec's event name),
    ``window_size``, ``steps``, and on the last step ``success``.
    """

    metadata = {"render_modes": []}

    def __init__(self, window_size: float = 20.0, normalize_obs: bool = False, render_mode=None, **overrides):
        if render_mode is not None:
            raise ValueError(f"UAVWindow-v0 has no render modes, got render_mode={render_mode!r}")
        self.params = dataclasses.replace(D.TaskParams(), **overrides) if overrides else D.TaskParams()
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
        self._gen = torch.Generator()
        self._gen.manual_seed(int(np.random.SeedSequence().generate_state(1)[0]))
        self._state: D.TaskState | None = None
        self._done = False

    def _obs(self) -> np.ndarray:
        s = self._state
        if self.normalize_obs:
            vec = D.normalized_observation(s, self.params)
        else:
            vec = torch.cat([s.pos, s.vel], dim=-1)
        return vec[0].numpy().astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._gen.manual_seed(int(seed))
        options = dict(options or {})
        unknown = set(options) - {"state", "window_size"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: 'state', 'window_size'")
        if "window_size" in options:
            self.params.check_window_size(options["window_size"])
            self.window_size = float(options["window_size"])
        window = torch.full((1, 2), self.window_size)
        if "state" in options:
            vec = torch.as_tensor(np.asarray(options["state"], dtype=np.float32)).reshape(-1)
            if vec.shape != (6,) or not bool(torch.isfinite(vec).all()):
                raise ValueError(f"options['state'] must be 6 finite floats [x, y, z, vx, vy, vz], got {options['state']!r}")
            self._state = D.state_from_vector(vec.unsqueeze(0), window)
        else:
            self._state = D.reset_state(window, self.params, self._gen)
        self._done = False
        return self._obs(), self._info(D.EVENT_NONE)

    def _info(self, event: int) -> dict:
        s = self._state
        return {
            "passed_windows": int(s.passed[0]),
            "event": None if event == D.EVENT_NONE else D.EVENT_NAMES[event],
            "window_size": self.window_size,
            "steps": int(s.steps[0]),
        }

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        a = torch.as_tensor(np.asarray(action, dtype=np.float32))
        if a.shape not in ((3,), (1, 3)):
            raise ValueError(f"action must have shape (3,), got {tuple(a.shape)}")
        a = a.reshape(1, 3)
        D.check_action(a, 1)
        out = D.step(self._state, a, self.params)
        self._state = out.state
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        self._done = terminated or truncated
        event = int(out.event[0])
        info = self._info(event)
        if self._done:
            info["success"] = event == D.EVENT_SUCCESS
        return self._obs(), float(out.reward[0]), terminated, truncated, info
