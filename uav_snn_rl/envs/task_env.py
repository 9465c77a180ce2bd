"""`UAVTaskEnv`: a level of the task family (``docs/task.md``) as a batch-locked TorchRL environment.

The same step as the paper env (:func:`uav_snn_rl.envs.dynamics.step`), given a per-episode layout's geometry
(:class:`~uav_snn_rl.envs.layouts.LayoutGeometry`) and a disturbance acceleration (wind + gust). Each row draws
its own layout and disturbances at reset, from the level's training or held-out ranges (:meth:`set_ranges`),
or flies a fixed track. Besides the paper env's entries it writes ``features``: what the agent observes in
physical units (noisy when the level adds sensor noise); :class:`~uav_snn_rl.envs.transforms.FeatureNorm`
scales them into ``observation``.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Unbounded

from uav_snn_rl.envs import dynamics, layouts
from uav_snn_rl.envs.tasks import MAX_DELAY, RANGE_SETS, TaskConfig, feature_count, task_from
from uav_snn_rl.envs.torchrl_env import UAVWindowEnv, observation_outputs, step_outputs_of


class UAVTaskEnv(UAVWindowEnv):
    """A task-family level; see :class:`UAVWindowEnv` for the common arguments and entries.

    Args:
        task: a :class:`~uav_snn_rl.envs.tasks.TaskConfig` (or a mapping / level name).
        ranges: ``"train"`` or ``"heldout"``: which of the level's ranges new episodes are drawn from.
        window_size: the curriculum's opening size ``s`` (also :meth:`set_window_size`): the next episodes'
            openings are scaled by ``s / 20`` and their centre offsets divided by it (20: the level itself).
    """

    def __init__(self, num_envs: int = 1, task=None, ranges: str = "train", **kwargs):
        task = task_from(task if task is not None else "offsets")
        params = kwargs.pop("params", None) or dynamics.TaskParams()
        kwargs["params"] = dataclasses.replace(params, **{k: kwargs.pop(k) for k in list(kwargs) if k in PARAM_NAMES})
        self.task: TaskConfig = level_task(task, kwargs["params"])
        compiled = bool(kwargs.get("compile_transition", False))
        self._family_transition = torch.compile(family_transition, dynamic=False) if compiled else family_transition
        self._fixed: layouts.Layout | None = None
        self._ranges_name = "train"
        super().__init__(num_envs=num_envs, **kwargs)
        self.set_ranges(ranges)
        self.scale_vector = feature_scale(self.task, self.params).to(self.device)
        B, dev = self.num_envs, self.device
        self._wind = torch.zeros(B, 3, device=dev)
        self._gust = torch.zeros(B, 3, device=dev)
        self._queue = torch.zeros(B, MAX_DELAY, 3, device=dev)
        self._delay = torch.zeros(B, dtype=torch.int64, device=dev)
        self._set_packed(layouts.pack(self._draw_layout()))
        if self.task.track is not None:
            self.set_layout(self.task.track)

    # ------------------------------------------------------------------------------------- settings
    @property
    def ranges(self):
        return getattr(self.task, self._ranges_name)

    def set_ranges(self, name: str) -> None:
        """Draw the next episodes from the level's ``"train"`` or ``"heldout"`` ranges."""
        if name not in RANGE_SETS:
            raise ValueError(f"ranges must be one of {', '.join(RANGE_SETS)}, got {name!r}")
        self._ranges_name = name
        ranges = self.ranges
        noises = (ranges.wind, ranges.gust_sigma, ranges.obs_noise_pos, ranges.obs_noise_vel, ranges.action_noise)
        self._disturbed = any(v > 0 for v in (*noises, ranges.delay[1]))

    def set_layout(self, track, env_ids=None) -> None:
        """Fly a fixed track (the yaml form, checked first) from the next episode on; ``None`` draws again."""
        self._fixed = (
            None
            if track is None
            else layouts.track_layout(track, self.task, self.num_envs, self.device, self.params.box)
        )

    @property
    def layout(self) -> layouts.Layout:
        """The running episodes' layouts (a copy)."""
        return layouts.unpack(self._packed, self.task.max_openings)

    def _set_packed(self, packed: torch.Tensor) -> None:
        self._packed = packed
        if self._fixed is not None or self.ranges.wall_prob > 0 or not hasattr(self, "_has_walls"):
            self._has_walls = bool(torch.isfinite(packed[..., -4:]).any())  # a sync: only where walls can be
        # else: drawn from ranges without walls; the running episodes keep theirs until they end

    def _geometry(self) -> layouts.LayoutGeometry:
        return layouts.LayoutGeometry(self._packed, self.task.max_openings, self.task, self._has_walls)

    def _draw_layout(self, rows: torch.Tensor | None = None) -> layouts.Layout:
        """Layouts for the next episodes of ``rows`` (indices; None: every row)."""
        if self._fixed is not None:
            return self._fixed if rows is None else layouts.Layout(*(t[rows] for t in self._fixed))
        size = self._next_window[:, 0] if rows is None else self._next_window[rows, 0]
        scale = (size / dynamics.FINAL_WINDOW_SIZE).clamp(min=1e-6)  # the curriculum's size s: sizes x s/20
        nominal = (self.params.window_center_y, self.params.window_center_z)
        n = self.num_envs if rows is None else int(rows.shape[0])
        return layouts.sample_layout(self.ranges, self.task, n, self.rng, self.device, scale, nominal)

    # --------------------------------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        super()._make_specs()
        B, dev = self.batch_size, self.device
        self.observation_spec["features"] = Unbounded(shape=(*B, feature_count(self.task)), device=dev)
        self.observation_spec["target_x"] = Unbounded(shape=(*B, 1), device=dev)
        K = self.task.num_planes
        self.observation_spec["passed_windows"] = Bounded(0, K, shape=(*B, 1), dtype=torch.int64, device=dev)

    # ---------------------------------------------------------------------------------- state access
    def get_task_state(self) -> dict:
        out = super().get_task_state()
        out["family"] = {
            "layout": self._packed.clone(),
            "wind": self._wind.clone(),
            "gust": self._gust.clone(),
            "queue": self._queue.clone(),
            "delay": self._delay.clone(),
            "ranges": self._ranges_name,
        }
        return out

    def set_task_state(self, saved: dict) -> None:
        super().set_task_state(saved)
        f = saved["family"]
        self._set_packed(f["layout"].to(self.device))
        self._wind, self._gust = f["wind"].to(self.device), f["gust"].to(self.device)
        self._queue, self._delay = f["queue"].to(self.device), f["delay"].to(self.device)
        self.set_ranges(f["ranges"])

    # ------------------------------------------------------------------------------------ reset/step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        if mask is None:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        return TensorDict(self._reset_rows(mask), batch_size=self.batch_size, device=self.device)

    def reset_all(self, layout=None, state=None) -> dict:
        """New episodes in every row (as :meth:`UAVWindowEnv.reset_all`). ``layout`` (a track in the yaml form,
        checked first) is flown by these episodes only; ``state`` (``[num_envs, 6]`` raw states) starts them
        there instead of the drawn start (the reset's observation is then that state's, without sensor noise)."""
        fixed = self._fixed
        if layout is not None:
            self._fixed = layouts.track_layout(layout, self.task, self.num_envs, self.device, self.params.box)
        try:
            out = self._reset_rows(torch.ones(self.batch_size, dtype=torch.bool, device=self.device))
        finally:
            self._fixed = fixed
        if state is None:
            return out
        vec = torch.as_tensor(state, dtype=torch.float32, device=self.device).reshape(self.num_envs, 6)
        self._state = self._state._replace(pos=vec[:, :3].clone(), vel=vec[:, 3:].clone())
        no_event = torch.zeros(self.num_envs, dtype=torch.int64, device=self.device)
        return {**out, **self._outputs(no_event, no_event.bool(), None)}

    def _reset_rows(self, mask: torch.Tensor) -> dict:
        """New episodes in the rows of ``mask``: draws (start noise, layout, wind, delay) for those rows only."""
        B, dev, ranges = self.num_envs, self.device, self.ranges
        rows = mask.nonzero().squeeze(-1)
        n = int(rows.shape[0])
        noise = torch.randn((n, 5), generator=self.rng, device=dev, dtype=torch.float32)
        drawn = self._draw_layout(rows)
        self._set_packed(self._packed.index_copy(0, rows, layouts.pack(drawn)))
        first = drawn.half[:, 0, 0] * 2.0  # the first plane's first opening: the episode's "window size"
        fresh = dynamics.start_state(first, noise, self.params)
        x0 = (drawn.planes[:, 0] - self.params.start_offset).clamp(min=0.0)  # the start is relative to the entry
        fresh = fresh._replace(pos=torch.cat([x0.unsqueeze(-1), fresh.pos[:, 1:]], dim=-1))
        self._state = dynamics.TaskState(*(old.index_copy(0, rows, new) for old, new in zip(self._state, fresh)))
        self._episode_reward = self._episode_reward.index_fill(0, rows, 0.0)
        wind = (2.0 * torch.rand((n, 3), generator=self.rng, device=dev) - 1.0) * ranges.wind
        delay = torch.randint(ranges.delay[0], ranges.delay[1] + 1, (n,), generator=self.rng, device=dev)
        self._wind = self._wind.index_copy(0, rows, wind)
        self._gust = self._gust.index_fill(0, rows, 0.0)
        self._queue = self._queue.index_fill(0, rows, 0.0)
        self._delay = self._delay.index_copy(0, rows, delay)
        zeros = torch.zeros(B, dtype=torch.int64, device=dev)
        done = torch.zeros((B, 1), dtype=torch.bool, device=dev)
        noise = self._observation_noise()  # only the new episodes' observation changes
        out = self._outputs(zeros, zeros.bool(), None if noise is None else noise * mask.unsqueeze(-1))
        out.update({"done": done, "terminated": done.clone(), "truncated": done.clone()})
        return out

    def _observation_noise(self) -> torch.Tensor | None:
        ranges = self.ranges
        if ranges.obs_noise_pos == 0 and ranges.obs_noise_vel == 0:
            return None
        n = torch.randn((self.num_envs, 6), generator=self.rng, device=self.device)
        std = torch.tensor([ranges.obs_noise_pos] * 3 + [ranges.obs_noise_vel] * 3, device=self.device)
        return n * std

    def _outputs(self, event, success, obs_noise, geo: layouts.LayoutGeometry | None = None) -> dict:
        out = observation_outputs(self._state, self._episode_reward, event, success, self.params)
        geo = geo or self._geometry()
        out["target_x"] = geo.plane(None, None, self._state.target).unsqueeze(-1)
        out["features"] = task_features(self._state, geo, self.task, self.params, obs_noise)
        return out

    def _disturb(self, action: torch.Tensor):
        """The action the UAV's actuators apply (delayed, noisy) and the wind + gust acceleration."""
        ranges, params = self.ranges, self.params
        n = torch.randn((self.num_envs, 6), generator=self.rng, device=self.device)
        applied = action
        if ranges.delay[1] > 0:
            delayed = self._queue.gather(1, (self._delay - 1).clamp(min=0).view(-1, 1, 1).expand(-1, 1, 3)).squeeze(1)
            applied = torch.where((self._delay > 0).unsqueeze(-1), delayed, action)
            self._queue = torch.cat([action.unsqueeze(1), self._queue[:, :-1]], dim=1)
        if ranges.action_noise > 0:
            applied = applied + ranges.action_noise * n[:, 3:]
        self._gust = (
            self._gust
            - ranges.gust_theta * self._gust * params.dt
            + ranges.gust_sigma * math.sqrt(params.dt) * n[:, :3]
        )
        return applied, self._wind + self._gust

    def step_outputs(self, action: torch.Tensor, transition_fn=None) -> dict:
        if self.validate_actions:
            dynamics.check_action(action, self.num_envs)
        action = action.to(torch.float32)
        disturbance = None
        if self._disturbed:
            action, disturbance = self._disturb(action)
        state, reward, outputs = self._family_transition(
            self._state,
            self._episode_reward,
            self._packed,
            action,
            disturbance,
            self._observation_noise(),
            self.params,
            self.task,
            self._has_walls,
        )
        self._state, self._episode_reward = state, reward
        return outputs


PARAM_NAMES = frozenset(f.name for f in dataclasses.fields(dynamics.TaskParams))
PAPER_LAYOUT = ("box", "entry_x", "corridor_length")  # the paper track's geometry; a level has its own


def level_task(task: TaskConfig, params: dynamics.TaskParams) -> TaskConfig:
    """The level flown with these ``env.*`` values: every :class:`TaskParams` field applies to a level (the
    start's ``window_center_*`` is its nominal centre, the curriculum's too), except the paper track's own
    geometry, refused in one line (a level's planes are ``task.*.entry_x``/``spacing`` or ``task.track``, its
    ranges checked against the box 100). ``env.window_rewards`` is a level's stage rewards when it has 3 planes
    and no ``task.window_rewards``, and is refused otherwise."""
    paper = dynamics.TaskParams()
    for name in PAPER_LAYOUT:
        if getattr(params, name) != getattr(paper, name):
            rule = f"{getattr(paper, name)!r} with task={task.name} (a level's planes: task.train/heldout, task.track)"
            dynamics.refuse(name, getattr(params, name), rule)
    if params.window_rewards == paper.window_rewards:
        return task
    if task.window_rewards is not None or task.num_planes != dynamics.NUM_WINDOWS:
        rule = f"{paper.window_rewards!r} with task={task.name}: its stage rewards are task.window_rewards"
        dynamics.refuse("window_rewards", params.window_rewards, rule)
    return dataclasses.replace(task, window_rewards=list(params.window_rewards))


def family_transition(state, episode_reward, packed, action, disturbance, obs_noise, params, task, has_walls):
    """The family env's step as one pure function (compilable with static shapes): the shared
    :func:`~uav_snn_rl.envs.dynamics.step` on the packed layouts' geometry, then the observation entries;
    returns ``(new state, new episode reward, step outputs)``."""
    geo = layouts.LayoutGeometry(packed, task.max_openings, task, has_walls)
    out = dynamics.step(state, action, params, geo, disturbance)
    episode_reward, outputs = step_outputs_of(out, episode_reward, params)
    outputs["target_x"] = geo.plane(None, None, out.state.target).unsqueeze(-1)
    outputs["features"] = task_features(out.state, geo, task, params, obs_noise)
    return out.state, episode_reward, outputs


def feature_scale(task: TaskConfig, params: dynamics.TaskParams) -> torch.Tensor:
    """What :class:`FeatureNorm` divides each feature by (box for lengths, v_max for speeds, 1 for the shape and
    for offsets already in units of the opening's half size)."""
    box, v = params.box, params.v_max
    scale = [box] * 3 + [v] * 3 + [box, box, 1.0, 1.0, 1.0] + [box] * 4
    if task.observe_next:
        scale += [box] * 5 + [1.0]
    return torch.tensor(scale, dtype=torch.float32)


def task_features(
    state: dynamics.TaskState, geo: layouts.LayoutGeometry, task: TaskConfig, params: dynamics.TaskParams, noise=None
):
    """The agent's observation in physical units, ``[B, 15]`` (``[B, 21]`` with ``observe_next``):
    ``[xt - x, y - cy, z - cz, vx, vy, vz, w, h, ellipse, (y - cy)/(w/2), (z - cz)/(h/2), left, right, top,
    bottom (, next plane's x - x, y - cy, z - cz, w, h, ellipse)]``: the target plane's opening nearest the
    UAV, the offset in units of its half size (what decides a pass), the clearance to each wall of the
    corridor the UAV is in (the box size where that side is open). ``noise`` ([B, 6], the sensor noise) is
    added to the observed position and velocity only."""
    pos, vel = state.pos, state.vel
    if noise is not None:
        pos, vel = pos + noise[:, :3], vel + noise[:, 3:]
    x, y, z = pos.unbind(-1)
    K, box = geo.num_planes(None, None), params.box
    view = geo.view(state.target)
    cols, dy, dz, hw, hh = _opening_features(view, x, y, z)
    if geo.walls:
        walls = view.walls
        in_corridor = ((state.target >= 1) & (state.target < K)).unsqueeze(-1)
        clear = torch.stack([walls[:, 0] - y, y - walls[:, 1], walls[:, 2] - z, z - walls[:, 3]], -1)
        clear = torch.where(in_corridor & torch.isfinite(clear), clear, box)
    else:  # no wall in any row: every side open
        clear = x.new_full((x.shape[0], 4), box)
    parts = [cols[:, :3], vel, cols[:, 3:], torch.stack([dy / hw, dz / hh], -1), clear]
    if task.observe_next:
        parts.append(_opening_features(geo.view((state.target + 1).clamp(max=K - 1)), x, y, z)[0])
    return torch.cat(parts, dim=-1)


def _opening_features(view: layouts.PlaneView, x, y, z):
    cy, cz, hw, hh, ell = layouts.nearest_opening(view, y, z)
    dy, dz = y - cy, z - cz
    return torch.stack([view.x - x, dy, dz, 2.0 * hw, 2.0 * hh, ell.to(torch.float32)], -1), dy, dz, hw, hh
