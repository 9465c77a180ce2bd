"""`UAVWindowEnv`: the one env of the task and its family, a batch-locked, pure-torch TorchRL environment.

The env is stateful (like TorchRL's wrappers of simulators) and built from four parts (``docs/task.md``): a
**track** (:mod:`uav_snn_rl.envs.tracks`: the paper's fixed layout or a level's per-row layouts), a **body**
(:class:`~uav_snn_rl.envs.dynamics.PointMass`), **disturbances** (:mod:`uav_snn_rl.envs.disturbances`) and an
**observation** (:mod:`uav_snn_rl.envs.observations`; normalised by a transform). All task logic is in
:mod:`uav_snn_rl.envs.dynamics`; the step of every track is :func:`transition`.
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uav_snn_rl.envs import dynamics, layouts
from uav_snn_rl.envs.bodies import action_bound_of, body_of
from uav_snn_rl.envs.disturbances import Disturbances
from uav_snn_rl.envs.observations import feature_scale, level_entries, privileged_count, privileged_features
from uav_snn_rl.envs.tasks import PAPER, check_track, feature_count, is_paper, level_task, task_from
from uav_snn_rl.envs.tracks import LevelTrack, PaperTrack


class UAVWindowEnv(EnvBase):
    """Point-mass UAV flying through the openings of a track in a 3-D box (``spec/environment.md``,
    ``docs/task.md``).

    Args:
        num_envs: batch size; the env is batch-locked to ``[num_envs]``.
        device: any torch device.
        window_size: the opening size (w = h) of every episode, until :meth:`set_window_size` changes it; on a
            level, the curriculum's size ``s`` (drawn openings scaled by ``s / 20``, offsets divided by it).
        seed: seeds the env's own ``torch.Generator`` (``None``: draw one from torch's global RNG).
        params: a :class:`~uav_snn_rl.envs.dynamics.TaskParams`; ``**overrides`` replace its fields.
        validate_actions: check every action's shape and finiteness (a ``ValueError`` otherwise).
        compile_transition: ``torch.compile`` the transition and the partial reset for this batch size (static shapes;
            a one-time compile of tens of seconds, then far fewer kernel launches per step).
        task: None or ``"paper"``: the paper track; a level (name, mapping or validated ``TaskConfig``): its track,
            disturbances and features. ``ranges``: the level's ``"train"`` or ``"heldout"`` ranges.
        body: ``"point_mass"`` (the paper's) or ``"quadrotor"`` (:mod:`uav_snn_rl.envs.quadrotor`; CTBR actions
            in [-1, 1], ``features`` on every track); ``envs/bodies.py``.
        replay_failed, replay_size: on a level, a new episode flies one of the last ``replay_size`` layouts an
            episode failed on with probability ``replay_failed`` (:class:`~uav_snn_rl.envs.tracks.FailureReplay`;
            ``curriculum.replay_failed``), else a fresh draw.
        edge_power: on a level, draws of the TRAINING ranges (layout numbers and wind) are pushed toward the
            ranges' ends (:func:`~uav_snn_rl.envs.layouts.toward_edges`; 1: uniform; ``curriculum.edge_power``);
            held-out draws stay uniform.
        privileged: on a level, also write ``privileged`` (what an asymmetric critic sees:
            :func:`~uav_snn_rl.envs.observations.privileged_features`; ``model.critic_input=privileged``).

    Observations (all ``[num_envs, k]``): ``state`` (raw ``[x, y, z, vx, vy, vz]``), ``target_x`` (plane of
    the next window), ``window_size`` (w, h), ``passed_windows``, ``step_count``, ``event`` (a
    ``dynamics.EVENT_*`` code: on a done step, how the episode ended), ``success``, ``episode_reward``; on a
    level also ``features`` (what the agent observes, physical units). The step count and episode reward are
    the task's own state (its timeout and events read them inside the step), so TorchRL's ``StepCounter`` /
    ``RewardSum`` transforms would only count them a second time.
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
        body: str = dynamics.PointMass.name,
        replay_failed: float = 0.0,
        replay_size: int = 4096,
        privileged: bool = False,
        edge_power: float = 1.0,
        **overrides,
    ):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        params = params or dynamics.TaskParams()
        if overrides:
            params = dataclasses.replace(params, **overrides)
        level = None if task is None or task == PAPER else task_from(task)  # where a level enters: validated once
        self.task = None if level is None or is_paper(level) else level_task(level, params)
        self.body = body_of(body)
        if self.body is not dynamics.PointMass and self.task is not None and self.task.observation != "absolute":
            raise ValueError(  # the body's feature scale reads the velocities where the absolute layout has them
                f"task.observation={self.task.observation!r} is invalid: must be absolute with body={self.body.name}"
            )
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.params, self.validate_actions, self.num_envs = params, validate_actions, int(num_envs)
        self.track = (
            PaperTrack(params) if self.task is None else LevelTrack(self.task, params, self.num_envs, self.device)
        )
        self.disturbances = Disturbances(self.num_envs, self.device, self.body.action_dim)
        compiled = (lambda fn: torch.compile(fn, dynamic=False)) if compile_transition else (lambda fn: fn)
        self._transition, self._reset_transition = compiled(transition), compiled(reset_transition)
        params.check_window_size(window_size)
        self._check_fixed_size(torch.as_tensor(float(window_size)))
        # window used by the *next* episode of each row (the curriculum writes it between episodes)
        self._next_window = torch.full((self.num_envs, 2), float(window_size), device=self.device)
        self._episode_reward = torch.zeros(self.num_envs, device=self.device)
        self._state = dynamics.reset_state(self._next_window, params)
        if self.body is not dynamics.PointMass:
            self._state = self.body.start(self._next_window, torch.zeros(self.num_envs, 5, device=self.device), params)
        self._make_specs()
        self.set_seed(int(torch.empty((), dtype=torch.int64).random_().item()) if seed is None else seed)
        self._edge_power = self._checked_edge_power(edge_power)
        self.set_ranges(ranges)
        if self.task is not None:
            self.scale_vector = feature_scale(self.task, params).to(self.device)
            self.track.set_packed(layouts.pack(self.track.draw(None, self._next_window, self.rng)), first=True)
            if self.task.track is not None:
                self.track.set_layout(self.task.track)
        if self.observes_body:  # the quadrotor observes itself on every track (its features, docs/task.md)
            target = feature_scale(self.task, params) if self.task is not None else _paper_scale(params)
            self.scale_vector = self.body.feature_scale(target).to(self.device)
        self._set_level_options(replay_failed, replay_size, privileged)

    def _checked_edge_power(self, power) -> float:
        if not 0 < float(power) <= 1:
            raise ValueError(f"edge_power={power!r} is invalid: must be in (0, 1] (1: uniform draws)")
        if float(power) != 1 and self.task is None:
            raise ValueError(f"edge_power={power!r} is invalid: must be 1 on the paper track (nothing is drawn)")
        return float(power)

    def _set_level_options(self, replay_failed: float, replay_size: int, privileged: bool) -> None:
        """Failure replay and the privileged entry: a level's only (the paper track has one layout, observed)."""
        if replay_failed:
            if self.task is None:
                raise ValueError(
                    f"replay_failed={replay_failed!r} is invalid: must be 0 on the paper track (one layout)"
                )
            self.track.set_replay(replay_failed, replay_size)
        self._failed = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)  # the last episode, per row
        if privileged and self.task is None:
            raise ValueError("privileged=True is invalid: must be False on the paper track (its state is observed)")
        self.privileged = bool(privileged)
        if self.privileged:
            self.observation_spec["privileged"] = Bounded(
                -5.0, 5.0, shape=(*self.batch_size, privileged_count(self.task)), device=self.device
            )

    # ----------------------------------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        params, B, dev = self.params, self.batch_size, self.device
        low = torch.tensor([0.0, 0.0, 0.0, -params.v_max, -params.v_max, -params.v_max])
        high = torch.tensor([params.box, params.box, params.box, params.v_max, params.v_max, params.v_max])
        if self.body is not dynamics.PointMass:  # no speed limit but its own physics
            low[3:], high[3:] = -float("inf"), float("inf")
        track = self.track.specs(B, dev)
        self.observation_spec = Composite(
            state=Bounded(low.expand(*B, 6), high.expand(*B, 6), shape=(*B, 6), device=dev),
            target_x=track["target_x"],
            window_size=Bounded(0.0, params.box, shape=(*B, 2), device=dev),
            passed_windows=track["passed_windows"],
            step_count=Bounded(0, params.max_steps, shape=(*B, 1), dtype=torch.int64, device=dev),
            event=Bounded(0, len(dynamics.EVENT_NAMES) - 1, shape=(*B, 1), dtype=torch.int64, device=dev),
            success=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            episode_reward=Unbounded(shape=(*B, 1), device=dev),
            shape=B,
            device=dev,
        )
        if self.task is not None or self.observes_body:
            width = (feature_count(self.task) if self.task is not None else 6) + getattr(self.body, "extra_features", 0)
            self.observation_spec["features"] = Unbounded(shape=(*B, width), device=dev)
        bound, dim = action_bound_of(self.body, params), self.body.action_dim
        self.action_spec = Bounded(-bound, bound, shape=(*B, dim), device=dev)
        self.reward_spec = Unbounded(shape=(*B, 1), device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            shape=B,
            device=dev,
        )

    @property
    def observes_body(self) -> bool:
        """Does the body add its own features (the quadrotor: attitude, rates, previous command)."""
        return self.body is not dynamics.PointMass

    # ------------------------------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        rng = torch.Generator(device=self.device)
        rng.manual_seed(int(seed))
        self.rng = rng

    # ------------------------------------------------------------------------------------ curriculum
    def set_window_size(self, size, env_ids: torch.Tensor | None = None) -> None:
        """Set the opening size (w = h, or a ``[..., 2]`` tensor of (w, h)) of the *next* episode.

        ``env_ids`` (indices or a bool mask) restricts it to some rows; the running episodes are not changed.
        """
        size = torch.as_tensor(size, dtype=torch.float32, device=self.device)
        self.params.check_window_size(size)
        self._check_fixed_size(size)
        if size.ndim == 0 or size.shape[-1] != 2:
            size = size.unsqueeze(-1).expand(*size.shape, 2)
        if env_ids is None:
            self._next_window[:] = size
        else:
            self._next_window[env_ids] = size

    def _check_fixed_size(self, size) -> None:
        """The curriculum scales drawn layouts, never a fixed track: another size than 20 there is refused."""
        if self.task is not None and self.task.track is not None and bool((size != dynamics.FINAL_WINDOW_SIZE).any()):
            got = float(torch.as_tensor(size).flatten()[0])
            raise ValueError(
                f"window size {got!r} is invalid: must be 20 with task.track (a fixed track is not scaled)"
            )

    @property
    def next_window_size(self) -> torch.Tensor:
        return self._next_window.clone()

    # ------------------------------------------------------------------------------------- the level
    @property
    def ranges(self):
        """The level's ranges new episodes are drawn from (None on the paper track)."""
        return None if self.task is None else self.track.ranges

    def set_ranges(self, name: str) -> None:
        """Draw the next episodes from the level's ``"train"`` or ``"heldout"`` ranges (the paper track has one
        fixed layout: both are it)."""
        self.track.set_ranges(name)
        extra = self.body.noise_std(self.ranges) if self.observes_body else None  # its attitude and rate sensors
        self.disturbances.set_ranges(self.ranges, extra)
        edge = self._edge_power if name == "train" else 1.0  # held-out draws stay uniform: the yardstick
        self.disturbances.edge_power = edge
        if self.task is not None:
            self.track.edge_power = edge

    def set_layout(self, track) -> None:
        """Fly a fixed track (the yaml form, checked here) from the next episode on; ``None`` draws again."""
        self.track.set_layout(None if track is None else self._checked_track(track))

    def _checked_track(self, track):
        if self.task is None:
            raise ValueError("a layout needs a level of the task family (task=...); the paper track is fixed")
        check_track(track, self.task, self.params.box)
        return track

    @property
    def layout(self) -> layouts.Layout | None:
        """The running episodes' layouts (a copy; None on the paper track)."""
        return self.track.layout

    def geometry(self) -> layouts.LayoutGeometry | None:
        """The running episodes' geometry hooks (None on the paper track: the step's own)."""
        return self.track.geometry()

    # --------------------------------------------------------------------------------- state access
    def get_task_state(self) -> dict:
        """Everything needed to continue the running episodes exactly (for checkpoints)."""
        out = {
            "task_state": {k: v.clone() for k, v in self._state._asdict().items()},
            "episode_reward": self._episode_reward.clone(),
            "next_window": self._next_window.clone(),
            "rng": self.rng.get_state(),
        }
        if self.task is not None:
            out["family"] = {**self.track.state(), **self.disturbances.state()}
        return out

    def set_task_state(self, saved: dict) -> None:
        task_state = dict(saved["task_state"])
        if "body" not in task_state:  # a checkpoint from before bodies had their own state: the point mass's
            task_state["body"] = torch.zeros(self.num_envs, 0)
        self._state = dynamics.TaskState(**{k: v.to(self.device) for k, v in task_state.items()})
        self._episode_reward = saved["episode_reward"].to(self.device)
        self._next_window = saved["next_window"].to(self.device)
        self.rng.set_state(saved["rng"])
        if self.task is not None:
            family = saved["family"]
            self.track.set_packed(family["layout"].to(self.device))
            if self.track.replay is not None and "replay" in family:
                self.track.replay.load(family["replay"])
            self.disturbances.load(family)
            self.set_ranges(family["ranges"])

    # ------------------------------------------------------------------------------------ reset/step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        if mask is None:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        return TensorDict(self._reset_rows(mask), batch_size=self.batch_size, device=self.device)

    def _reset_rows(self, mask: torch.Tensor) -> dict:
        """New episodes in the rows of ``mask``. The paper track draws one start per row of the batch (its
        random stream, unchanged); a level draws start, layout and disturbances for the reset rows only."""
        if self.task is None:
            noise = torch.randn((self.num_envs, 5), generator=self.rng, device=self.device, dtype=torch.float32)
            if self.body is dynamics.PointMass:
                self._state, self._episode_reward, outputs = self._reset_transition(
                    self._state, self._episode_reward, mask, self._next_window, noise, self.params
                )
                return outputs
            self._state, self._episode_reward, outputs = self._reset_transition(
                self._state, self._episode_reward, mask, self._next_window, noise, self.params, body=self.body
            )
            return outputs
        rows = mask.nonzero().squeeze(-1)
        noise = torch.randn((int(rows.shape[0]), 5), generator=self.rng, device=self.device, dtype=torch.float32)
        drawn = self.track.draw(rows, self._next_window, self.rng)
        packed = layouts.pack(drawn)
        replay = self.track.replay
        if replay is not None and self.track.fixed is None:
            replay.push(self.track.packed[rows[self._failed[rows]]])  # the layouts these rows just failed on
            packed, replayed = replay.replace(packed, self.rng)
            if bool(replayed.any()):
                drawn = layouts.unpack(packed, self.task.max_openings)
        self.track.set_packed(self.track.packed.index_copy(0, rows, packed))
        first = drawn.half[:, 0, 0] * 2.0  # the first plane's first opening: the episode's "window size"
        fresh = self.body.start(first, noise, self.params, drawn.planes[:, 0])
        self._state = dynamics.TaskState(*(old.index_copy(0, rows, new) for old, new in zip(self._state, fresh)))
        self._episode_reward = self._episode_reward.index_fill(0, rows, 0.0)
        self.disturbances.start(rows, self.rng)
        noise = self.disturbances.observation_noise(self.rng)  # only the new episodes' observation changes
        return self._reset_entries(None if noise is None else noise * mask.unsqueeze(-1))

    def _reset_entries(self, obs_noise=None) -> dict:
        """What a reset reports for the current state: its observation entries, no event, not done."""
        out = reset_outputs(self._state, self._episode_reward, self.params)
        if self.task is not None:
            level_noise = None if obs_noise is None else obs_noise[:, :6]
            out.update(level_entries(self._state, self.geometry(), self.task, self.params, level_noise))
            if self.privileged:
                out["privileged"] = self._privileged()
        if self.observes_body:
            out["features"] = body_features(self.body, self._state, out, self.params, obs_noise)
        return out

    def _privileged(self) -> torch.Tensor:
        d = self.disturbances
        return privileged_features(self._state, self.geometry(), self.task, self.params, d.wind + d.gust, d.delay)

    def reset_all(self, layout=None, state=None) -> dict:
        """Start a new episode in every row; returns the reset outputs as plain tensors (what ``reset()`` puts in
        its tensordict), for lean loops that skip the tensordict machinery (the episode collector). ``layout``
        (a level's track, the yaml form, checked here) is flown by these episodes only; ``state``
        (``[num_envs, 6]`` raw states) starts them there (the reset's observation then has no sensor noise)."""
        if self.task is None and layout is None and self.observes_body:
            out = self._reset_rows(torch.ones(self.batch_size, dtype=torch.bool, device=self.device))
        elif self.task is None and layout is None:
            self._state = dynamics.reset_state(self._next_window, self.params, self.rng)
            self._episode_reward = torch.zeros_like(self._episode_reward)
            out = reset_outputs(self._state, self._episode_reward, self.params)
        else:
            fixed = self.track.fixed
            if layout is not None:
                self.track.set_layout(self._checked_track(layout))
            try:
                out = self._reset_rows(torch.ones(self.batch_size, dtype=torch.bool, device=self.device))
            finally:
                self.track.fixed = fixed
        if state is None:
            return out
        vec = torch.as_tensor(state, dtype=torch.float32, device=self.device).reshape(self.num_envs, 6)
        self._state = self._state._replace(pos=vec[:, :3].clone(), vel=vec[:, 3:].clone())
        return self._reset_entries()

    def set_body_state(self, body: torch.Tensor) -> None:
        """Set the running episodes' body state (``[num_envs, k]``, e.g. a quadrotor's attitude; tests, tools)."""
        body = torch.as_tensor(body, dtype=torch.float32, device=self.device)
        if tuple(body.shape) != (self.num_envs, self.body.state_width):
            raise ValueError(
                f"body state must have shape ({self.num_envs}, {self.body.state_width}), got {tuple(body.shape)}"
            )
        self._state = self._state._replace(body=body.clone())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return TensorDict(self.step_outputs(tensordict.get("action")), batch_size=self.batch_size, device=self.device)

    def step_outputs(self, action: torch.Tensor, transition_fn=None) -> dict:
        """One step from an env-scale action; returns the step outputs as plain tensors (what ``_step`` puts
        in its tensordict). ``transition_fn`` replaces :func:`transition` on the paper track by an equivalent (a
        compiled one, possibly adding outputs); a level always runs its own (compiled by ``compile_transition``)."""
        if self.validate_actions:
            dynamics.check_action(action, self.num_envs, self.body.action_dim)
        if self.task is None and self.observes_body:
            self._state, self._episode_reward, outputs = self._transition(
                self._state, self._episode_reward, action, self.params, body=self.body
            )
            return outputs
        if self.task is None:
            self._state, self._episode_reward, outputs = (transition_fn or self._transition)(
                self._state, self._episode_reward, action, self.params, body=self.body
            )
            return outputs
        dt = self.params.dt if self.body is dynamics.PointMass else self.body.p.control_dt  # the gust's time step
        action, disturbance = self.disturbances.apply(action.to(torch.float32), self.rng, dt)
        track = self.track
        self._state, self._episode_reward, outputs = self._transition(
            self._state,
            self._episode_reward,
            action,
            self.params,
            track.packed,
            self.task,
            track.has_walls,
            disturbance,
            self.disturbances.observation_noise(self.rng),
            body=self.body,
        )
        if track.replay is not None:
            self._failed = (outputs["done"] & ~outputs["success"]).squeeze(-1)
        if self.privileged:
            outputs["privileged"] = self._privileged()
        return outputs


class UAVTaskEnv(UAVWindowEnv):
    """A level of the task family (``docs/task.md``): the one env with ``task`` given (``"offsets"`` if not);
    it adds nothing of its own."""

    def __init__(self, num_envs: int = 1, task=None, ranges: str = "train", **kwargs):
        super().__init__(num_envs=num_envs, task=task if task is not None else "offsets", ranges=ranges, **kwargs)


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


def reset_transition(
    state: dynamics.TaskState,
    episode_reward: torch.Tensor,
    mask: torch.Tensor,
    window: torch.Tensor,
    noise: torch.Tensor,
    params: dynamics.TaskParams,
    body=dynamics.PointMass,
) -> tuple[dynamics.TaskState, torch.Tensor, dict]:
    """New episodes (from ``noise``, as :func:`dynamics.reset_state`) in the rows where ``mask`` is set;
    returns ``(new state, new episode reward, reset outputs)``, the other rows' entries unchanged. ``body``
    starts them (the point mass: :func:`dynamics.start_state`)."""
    fresh = (
        dynamics.start_state(window, noise, params) if body is dynamics.PointMass else body.start(window, noise, params)
    )
    m2 = mask.unsqueeze(-1)
    merged = dynamics.TaskState(
        *(torch.where(m2 if old.ndim == 2 else mask, new, old) for old, new in zip(state, fresh))
    )
    episode_reward = torch.where(mask, 0.0, episode_reward)
    outputs = reset_outputs(merged, episode_reward, params)
    if body is not dynamics.PointMass:
        outputs["features"] = body_features(body, merged, outputs, params)
    return merged, episode_reward, outputs


def transition(
    state: dynamics.TaskState,
    episode_reward: torch.Tensor,
    action: torch.Tensor,
    params: dynamics.TaskParams,
    layout: torch.Tensor | None = None,
    level=None,
    walls: bool = False,
    disturbance: torch.Tensor | None = None,
    obs_noise: torch.Tensor | None = None,
    body=dynamics.PointMass,
) -> tuple[dynamics.TaskState, torch.Tensor, dict]:
    """The env's whole step as one pure function (compilable with static shapes): ``(new state, new episode
    reward, step outputs)``. ``layout`` None: the paper track; else a level's :func:`~layouts.pack`ed layouts,
    its validated ``level`` and whether any row has ``walls``, with the disturbance acceleration and the sensor
    noise of the level's features; ``body`` the env's body part."""
    geo = None if layout is None else layouts.LayoutGeometry(layout, level.max_openings, level, walls)
    out = dynamics.step(state, action, params, geo, disturbance, body)
    episode_reward, outputs = step_outputs_of(out, episode_reward, params)
    if geo is not None:
        noise = obs_noise if obs_noise is None or body is dynamics.PointMass else obs_noise[:, :6]
        outputs.update(level_entries(out.state, geo, level, params, noise))
    if body is not dynamics.PointMass:
        outputs["features"] = body_features(body, out.state, outputs, params, obs_noise)
    return out.state, episode_reward, outputs


def body_features(body, state: dynamics.TaskState, outputs: dict, params, obs_noise=None) -> torch.Tensor:
    """A body's observation: the track's target features (a level's ``features``, else the paper's 6 raw target
    features) followed by what the body adds (:meth:`Quadrotor.features`; its sensor noise after the first 6)."""
    from uav_snn_rl.envs.quadrotor import paper_target_features

    target = outputs["features"] if "features" in outputs else paper_target_features(state, params)
    extra_noise = None if obs_noise is None or obs_noise.shape[-1] <= 6 else obs_noise[:, 6:]
    return body.features(state, target, extra_noise)


def _paper_scale(params: dynamics.TaskParams) -> torch.Tensor:
    """The paper track's 6 target features' scale (the paper's observation: lengths by the box, speeds by v_max)."""
    return torch.tensor([params.box] * 3 + [params.v_max] * 3, dtype=torch.float32)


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
