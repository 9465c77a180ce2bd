"""`UAVWindowEnv`: the one env of the task and its family, a batch-locked, pure-torch TorchRL environment.

The env is stateful (like TorchRL's wrappers of simulators) and composed of four parts (``docs/task.md``): a
**track** (:mod:`uav_snn_rl.envs.tracks`: the paper's fixed layout or a level's per-row layouts, each with its
geometry), a **body** (:mod:`uav_snn_rl.envs.bodies`), **disturbances** (:mod:`uav_snn_rl.envs.disturbances`) and
an **observation** (the track's features, then the body's; normalised by a transform). The env tests neither the
kind of its track nor of its body: each part answers through its interface. All task logic is in
:mod:`uav_snn_rl.envs.dynamics`; the step of every track and body is :func:`transition`.
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.bodies import DEFAULT_BODY, body_of
from uav_snn_rl.envs.disturbances import Disturbances
from uav_snn_rl.envs.refusals import refuse
from uav_snn_rl.envs.tracks import flying, track_for


class UAVWindowEnv(EnvBase):
    """A UAV flying through the openings of a track in a 3-D box (``spec/environment.md``, ``docs/task.md``).

    Args:
        num_envs: batch size; the env is batch-locked to ``[num_envs]``. ``device``: any torch device.
        window_size: the opening size (w = h) until :meth:`set_window_size` changes it; on a level, the
            curriculum's size ``s`` (drawn openings scaled by ``s / 20``, offsets divided by it).
        seed: seeds the env's own ``torch.Generator`` (``None``: one drawn from torch's global RNG).
        params: a :class:`~uav_snn_rl.envs.dynamics.TaskParams`; ``**overrides`` replace its fields.
        validate_actions: check every action's shape and finiteness (a ``ValueError`` otherwise).
        compile_transition: ``torch.compile`` the transition for this batch size (static shapes: a compile of
            tens of seconds once, then far fewer kernel launches per step).
        task: None or ``"paper"``: the paper track; a level (name, mapping or ``TaskConfig``): its track,
            disturbances and features. ``ranges``: the level's ``"train"`` or ``"heldout"`` ranges.
        body: a name of :data:`~uav_snn_rl.envs.bodies.BODIES` (``"point_mass"``, the paper's; ``"quadrotor"``,
            ``"x500"``: CTBR actions in [-1, 1], ``features`` on every track) or a body object.
        replay_failed, replay_size: on a level, a new episode flies one of the last ``replay_size`` failed layouts
            with probability ``replay_failed`` (:class:`~uav_snn_rl.envs.tracks.FailureReplay`).
        edge_power: on a level, training draws (layout numbers, wind) are pushed toward the ranges' ends
            (:func:`~uav_snn_rl.envs.layouts.toward_edges`; 1: uniform); held-out draws stay uniform.
        privileged: on a level, also write ``privileged`` (what an asymmetric critic sees).

    Observations (``[num_envs, k]``): ``state`` (raw ``[x, y, z, vx, vy, vz]``), ``target_x``, ``window_size``
    (w, h), ``passed_windows``, ``step_count``, ``event`` (``dynamics.EVENT_*``: on a done step, how the episode
    ended), ``success``, ``episode_reward``, and ``features`` where the track or body has them (physical units).
    The step count and episode reward are the task's own state (its timeout and events read them in the step),
    so TorchRL's ``StepCounter`` / ``RewardSum`` would only count them a second time.
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        window_size: float = dynamics.FINAL_WINDOW_SIZE,
        seed: int | None = None,
        params: dynamics.TaskParams | None = None,
        validate_actions: bool = True,
        compile_transition: bool = False,
        task=None,
        ranges: str = "train",
        body: str = DEFAULT_BODY,
        replay_failed: float = 0.0,
        replay_size: int = 4096,
        privileged: bool = False,
        edge_power: float = 1.0,
        **overrides,
    ):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not 0 < float(edge_power) <= 1:
            refuse("edge_power", edge_power, "in (0, 1] (1: uniform draws)")
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.params = params = dataclasses.replace(params or dynamics.TaskParams(), **overrides)
        self.num_envs, self.validate_actions, self.privileged = int(num_envs), validate_actions, bool(privileged)
        self.track = track_for(task, params, self.num_envs, self.device)  # where a level enters: validated once
        self.task, self.body = self.track.level, body_of(body)  # the level is None on the paper track
        self.body.check_level(self.task)
        self.track.configure(replay_failed, replay_size, edge_power, privileged)
        self.disturbances = Disturbances(self.num_envs, self.device, self.body.action_dim)
        self._transition = torch.compile(transition, dynamic=False) if compile_transition else transition
        self._check_window_size(window_size)
        # window used by the *next* episode of each row (the curriculum writes it between episodes)
        self._next_window = torch.full((self.num_envs, 2), float(window_size), device=self.device)
        self._episode_reward = torch.zeros(self.num_envs, device=self.device)
        # a start until the first reset, drawn from torch's global RNG as since version one (the trainer builds
        # its env before its networks: their initial weights follow this draw)
        noise = torch.randn((self.num_envs, 5), device=self.device, dtype=torch.float32)
        self._state = self.body.start(self._next_window, noise, params)
        self.writes_features = self.track.has_features or self.body.extra_features > 0
        self.scale_vector = self.body.feature_scale(self.track.feature_scale(params)).to(self.device)
        specs = env_specs(params, self.track, self.body, self.batch_size, self.device, self.privileged)
        self.observation_spec, self.action_spec, self.reward_spec, self.done_spec = specs
        self.set_seed(int(torch.empty((), dtype=torch.int64).random_().item()) if seed is None else seed)
        self._edge_power = float(edge_power)
        self.set_ranges(ranges)
        self.track.prepare(self._next_window, self.rng)

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator(device=self.device)
        self.rng.manual_seed(int(seed))

    # ------------------------------------------------------------------------------ curriculum, level
    def set_window_size(self, size, env_ids: torch.Tensor | None = None) -> None:
        """Set the opening size (w = h, or a ``[..., 2]`` tensor of (w, h)) of the *next* episode; ``env_ids``
        (indices or a bool mask) restricts it to some rows. The running episodes are not changed."""
        size = torch.as_tensor(size, dtype=torch.float32, device=self.device)
        self._check_window_size(size)
        if size.ndim == 0 or size.shape[-1] != 2:
            size = size.unsqueeze(-1).expand(*size.shape, 2)
        self._next_window[slice(None) if env_ids is None else env_ids] = size

    def _check_window_size(self, size) -> None:
        self.params.check_window_size(size)
        self.track.check_window_size(torch.as_tensor(size, dtype=torch.float32))

    @property
    def next_window_size(self) -> torch.Tensor:
        return self._next_window.clone()

    def set_ranges(self, name: str) -> None:
        """Draw the next episodes from the level's ``"train"`` or ``"heldout"`` ranges (the paper track has one
        fixed layout: both are it)."""
        self.track.set_ranges(name)
        ranges = self.track.ranges
        self.disturbances.set_ranges(ranges, self.body.noise_std(ranges))  # and the body's own sensors
        edge = self._edge_power if name == "train" else 1.0  # held-out draws stay uniform: the yardstick
        self.disturbances.edge_power = self.track.edge_power = edge

    def set_layout(self, track) -> None:
        """Fly a fixed track (the yaml form, checked here) from the next episode on; ``None`` draws again."""
        self.track.set_layout(track)

    @property
    def layout(self):
        """The running episodes' layouts (a copy; None on the paper track)."""
        return self.track.layout

    def geometry(self):
        """The running episodes' geometry (:func:`dynamics.step`'s hooks)."""
        return self.track.geometry()

    # ------------------------------------------------------------------------------------ state access
    def get_task_state(self) -> dict:
        """Everything needed to continue the running episodes exactly (for checkpoints)."""
        out = {
            "task_state": {k: v.clone() for k, v in self._state._asdict().items()},
            "episode_reward": self._episode_reward.clone(),
            "next_window": self._next_window.clone(),
            "rng": self.rng.get_state(),
        }
        if (track := self.track.state()) is not None:
            out["family"] = {**track, **self.disturbances.state()}
        return out

    def set_task_state(self, saved: dict) -> None:
        # a checkpoint from before bodies had their own state holds the point mass's: no body columns
        task_state = {"body": torch.zeros(self.num_envs, 0), **saved["task_state"]}
        self._state = dynamics.TaskState(**{k: v.to(self.device) for k, v in task_state.items()})
        self._episode_reward = saved["episode_reward"].to(self.device)
        self._next_window = saved["next_window"].to(self.device)
        self.rng.set_state(saved["rng"])
        if "family" in saved:
            self.track.load(saved["family"])
            self.disturbances.load(saved["family"])
            self.set_ranges(saved["family"]["ranges"])

    def set_body_state(self, body: torch.Tensor) -> None:
        """Set the running episodes' body state (``[num_envs, k]``, e.g. a quadrotor's attitude; tests, tools)."""
        body = torch.as_tensor(body, dtype=torch.float32, device=self.device)
        if tuple(body.shape) != (want := (self.num_envs, self.body.state_width)):
            raise ValueError(f"body state must have shape {want}, got {tuple(body.shape)}")
        self._state = self._state._replace(body=body.clone())

    # -------------------------------------------------------------------------------------- reset/step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        every = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        mask = every if tensordict is None else tensordict.get("_reset", every)
        return TensorDict(self._reset_rows(mask.reshape(self.batch_size)), self.batch_size, device=self.device)

    def _reset_rows(self, mask: torch.Tensor) -> dict:
        """New episodes in the rows of ``mask``: the track says which rows' starts are drawn (the paper's random
        stream draws one per row of the batch, a level's the reset rows') and where they start."""
        rows = self.track.start_rows(mask)
        noise = torch.randn((int(rows.shape[0]), 5), generator=self.rng, device=self.device, dtype=torch.float32)
        starts = self.track.start(rows, self._next_window, self.rng)
        fresh = self.body.start(starts.window, noise, self.params, starts.entry)
        self._state = replace_rows(self._state, fresh, mask, rows)
        self._episode_reward = torch.where(mask, 0.0, self._episode_reward)
        self.disturbances.start(rows, self.rng)
        noise = self.disturbances.observation_noise(self.rng)  # only the new episodes' observation changes
        return self._reset_entries(None if noise is None else noise * mask.unsqueeze(-1))

    def _reset_entries(self, obs_noise=None) -> dict:
        """What a reset reports for the current state: its observation entries, no event, not done."""
        outputs = reset_outputs(self._state, self._episode_reward, self.params)
        return self._with_privileged(observe(outputs, self._state, self.params, self.geometry(), self.body, obs_noise))

    def _with_privileged(self, outputs: dict) -> dict:
        if self.privileged:  # what the asymmetric critic reads, after the observation
            outputs["privileged"] = self.track.privileged(self._state, self.disturbances, self.params)
        return outputs

    def reset_all(self, layout=None, state=None) -> dict:
        """Start a new episode in every row; returns the reset outputs as plain tensors (what ``reset()`` puts in
        its tensordict), for lean loops that skip the tensordict machinery (the episode collector). ``layout``
        (a level's track, the yaml form, checked here) is flown by these episodes only; ``state``
        (``[num_envs, 6]`` raw states) starts them there (the reset's observation then has no sensor noise)."""
        with flying(self.track, layout):
            out = self._reset_rows(torch.ones(self.batch_size, dtype=torch.bool, device=self.device))
        if state is None:
            return out
        vec = torch.as_tensor(state, dtype=torch.float32, device=self.device).reshape(self.num_envs, 6)
        self._state = self._state._replace(pos=vec[:, :3].clone(), vel=vec[:, 3:].clone())
        return self._reset_entries()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return TensorDict(self.step_outputs(tensordict.get("action")), self.batch_size, device=self.device)

    def step_outputs(self, action: torch.Tensor, transition_fn=None) -> dict:
        """One step from an env-scale action; returns the step outputs as plain tensors (what ``_step`` puts
        in its tensordict). ``transition_fn`` replaces :func:`transition` by an equivalent (a compiled one,
        possibly adding outputs: the episode collector's)."""
        if self.validate_actions:
            dynamics.check_action(action, self.num_envs, self.body.action_dim)
        dt = self.body.control_dt(self.params)  # the gust's time step
        action, disturbance = self.disturbances.apply(action.to(torch.float32), self.rng, dt)
        obs_noise, geometry = self.disturbances.observation_noise(self.rng), self.geometry()
        self._state, self._episode_reward, outputs = (transition_fn or self._transition)(
            self._state, self._episode_reward, action, self.params, geometry, disturbance, obs_noise, body=self.body
        )
        self.track.after_step(outputs)
        return self._with_privileged(outputs)


class UAVTaskEnv(UAVWindowEnv):
    """A level of the task family (``docs/task.md``): the one env with ``task`` given (``"offsets"`` if not);
    it adds nothing of its own."""

    def __init__(self, num_envs: int = 1, task=None, ranges: str = "train", **kwargs):
        super().__init__(num_envs=num_envs, task=task if task is not None else "offsets", ranges=ranges, **kwargs)


def env_specs(params: dynamics.TaskParams, track, body, B: torch.Size, dev, privileged: bool = False) -> tuple:
    """``(observation, action, reward, done)`` specs of the env's entries: those every track and body has, then
    ``features`` where the track or the body observes some and ``privileged`` if asked."""
    speed = body.speed_limit(params)
    low = torch.tensor([0.0, 0.0, 0.0, -speed, -speed, -speed])
    high = torch.tensor([params.box, params.box, params.box, speed, speed, speed])
    planes = track.specs(B, dev)
    observation = Composite(
        state=Bounded(low.expand(*B, 6), high.expand(*B, 6), shape=(*B, 6), device=dev),
        target_x=planes["target_x"],
        window_size=Bounded(0.0, params.box, shape=(*B, 2), device=dev),
        passed_windows=planes["passed_windows"],
        step_count=Bounded(0, params.max_steps, shape=(*B, 1), dtype=torch.int64, device=dev),
        event=Bounded(0, len(dynamics.EVENT_NAMES) - 1, shape=(*B, 1), dtype=torch.int64, device=dev),
        success=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
        episode_reward=Unbounded(shape=(*B, 1), device=dev),
        shape=B,
        device=dev,
    )
    if track.has_features or body.extra_features > 0:
        observation["features"] = Unbounded(shape=(*B, track.feature_width + body.extra_features), device=dev)
    if privileged:
        observation["privileged"] = Bounded(-5.0, 5.0, shape=(*B, track.privileged_count()), device=dev)
    bound = body.action_bound(params)
    action = Bounded(-bound, bound, shape=(*B, body.action_dim), device=dev)
    flag = Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev)
    done = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=B, device=dev)
    return observation, action, Unbounded(shape=(*B, 1), device=dev), done


def observation_outputs(
    state: dynamics.TaskState,
    episode_reward: torch.Tensor,
    event: torch.Tensor,
    success: torch.Tensor,
    params: dynamics.TaskParams,
) -> dict:
    """The env's observation entries (``[B, k]`` each) for a state."""
    return {
        "state": torch.cat([state.pos, state.vel], dim=-1),
        "target_x": dynamics.target_plane(state.target, params).unsqueeze(-1),
        "window_size": state.window,
        "passed_windows": state.passed.unsqueeze(-1),
        "step_count": state.steps.unsqueeze(-1),
        "event": event.unsqueeze(-1),
        "success": success.unsqueeze(-1),
        "episode_reward": episode_reward.unsqueeze(-1),
    }


def replace_rows(state: dynamics.TaskState, fresh: dynamics.TaskState, mask: torch.Tensor, rows) -> dynamics.TaskState:
    """``state`` with the rows of ``mask`` taken from ``fresh``, which holds either every row or only ``rows``."""
    m2, every_row = mask.unsqueeze(-1), int(rows.shape[0]) == int(mask.shape[0])
    return dynamics.TaskState(
        *(
            torch.where(m2 if old.ndim == 2 else mask, new if every_row else old.index_copy(0, rows, new), old)
            for old, new in zip(state, fresh)
        )
    )


def reset_outputs(state: dynamics.TaskState, episode_reward: torch.Tensor, params: dynamics.TaskParams) -> dict:
    """What a reset reports for a state: its observation entries, no event, not done."""
    zeros = torch.zeros(state.steps.shape, dtype=torch.int64, device=state.steps.device)
    done = torch.zeros((*state.steps.shape, 1), dtype=torch.bool, device=state.steps.device)
    return {
        **observation_outputs(state, episode_reward, zeros, zeros.bool(), params),
        "done": done,
        "terminated": done.clone(),
        "truncated": done.clone(),
    }


def transition(
    state: dynamics.TaskState,
    episode_reward: torch.Tensor,
    action: torch.Tensor,
    params: dynamics.TaskParams,
    geometry=dynamics.PAPER_GEOMETRY,
    disturbance: torch.Tensor | None = None,
    obs_noise: torch.Tensor | None = None,
    body=dynamics.POINT_MASS,
) -> tuple[dynamics.TaskState, torch.Tensor, dict]:
    """The env's whole step as one pure function (compilable with static shapes): ``(new state, new episode
    reward, step outputs)``. ``geometry`` is the track's (the paper's, or a level's
    :class:`~uav_snn_rl.envs.tracks.LevelGeometry`), ``disturbance`` the wind + gust acceleration, ``obs_noise`` the
    sensor noise of the observed features (position and velocity first, then the body's own), ``body`` the
    env's body part."""
    out = dynamics.step(state, action, params, geometry, disturbance, body)
    episode_reward, outputs = step_outputs_of(out, episode_reward, params)
    return out.state, episode_reward, observe(outputs, out.state, params, geometry, body, obs_noise)


def observe(outputs: dict, state: dynamics.TaskState, params, geometry, body, obs_noise=None) -> dict:
    """``outputs`` with the observation's entries for ``state``: the track's (a level's ``target_x`` and
    ``features``), then the body's features where it adds some (the track's target features followed by what the
    body adds; its sensor noise after the first 6 columns)."""
    target_noise = None if obs_noise is None else obs_noise[:, :6]
    outputs.update(geometry.observation(state, params, target_noise))
    if body.extra_features:
        target = outputs["features"] if "features" in outputs else geometry.target_features(state, params)
        extra_noise = None if obs_noise is None or obs_noise.shape[-1] <= 6 else obs_noise[:, 6:]
        outputs["features"] = body.features(state, target, extra_noise)
    return outputs


def step_outputs_of(out: dynamics.StepOutcome, episode_reward: torch.Tensor, params: dynamics.TaskParams) -> tuple:
    """``(new episode reward, step outputs)`` of a step's outcome: the observation entries of its new state, its
    reward, done flags and ending event (every track's)."""
    episode_reward = episode_reward + out.reward
    done = out.terminated | out.truncated
    event = torch.where(done, dynamics.ending_event(out.event, out.truncated), out.event)
    success = event == dynamics.EVENT_SUCCESS
    outputs = observation_outputs(out.state, episode_reward, event, success, params)
    outputs.update(
        {
            "reward": out.reward.unsqueeze(-1),
            "done": done.unsqueeze(-1),
            "terminated": out.terminated.unsqueeze(-1),
            "truncated": out.truncated.unsqueeze(-1),
        }
    )
    return episode_reward, outputs
