"""`UAVWindowEnv`: the task as a batch-locked, pure-torch TorchRL environment.

The env is stateful (like TorchRL's wrappers of simulators): it keeps a :class:`TaskState` per row and
hands the raw state plus the per-episode figures out as observations. All task logic is in
:mod:`uav_snn_rl.envs.dynamics`.
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uav_snn_rl.envs import dynamics


class UAVWindowEnv(EnvBase):
    """Point-mass UAV flying through three windows in a 3-D box (``spec/environment.md``).

    Args:
        num_envs: batch size; the env is batch-locked to ``[num_envs]``.
        device: any torch device.
        window_size: the opening size (w = h) of every episode, until :meth:`set_window_size` changes it.
        seed: seeds the env's own ``torch.Generator`` (``None``: draw one from torch's global RNG).
        params: a :class:`~uav_snn_rl.envs.dynamics.TaskParams`; ``**overrides`` replace its fields.
        validate_actions: check every action's shape and finiteness (a ``ValueError`` otherwise).
        compile_transition: ``torch.compile`` the transition and the partial reset for this batch size (static shapes;
            a one-time compile of tens of seconds, then far fewer kernel launches per step).

    Observations (all ``[num_envs, k]``): ``state`` (raw ``[x, y, z, vx, vy, vz]``), ``target_x`` (plane of
    the next window), ``window_size`` (w, h), ``passed_windows``, ``step_count``, ``event`` (a
    ``dynamics.EVENT_*`` code: on a done step, how the episode ended), ``success``, ``episode_reward``.
    The step count and episode reward are the task's own state (its timeout and events read them inside the
    step), so TorchRL's ``StepCounter`` / ``RewardSum`` transforms would only count them a second time.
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
        **overrides,
    ):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        params = params or dynamics.TaskParams()
        if overrides:
            params = dataclasses.replace(params, **overrides)
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.params = params
        self.validate_actions = validate_actions
        self.num_envs = int(num_envs)
        compiled = (lambda fn: torch.compile(fn, dynamic=False)) if compile_transition else (lambda fn: fn)
        self._transition, self._reset_transition = compiled(transition), compiled(reset_transition)
        params.check_window_size(window_size)
        # window used by the *next* episode of each row (the curriculum writes it between episodes)
        self._next_window = torch.full((self.num_envs, 2), float(window_size), device=self.device)
        self._episode_reward = torch.zeros(self.num_envs, device=self.device)
        self._state = dynamics.reset_state(self._next_window, params)
        self._make_specs()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ----------------------------------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        params, B, dev = self.params, self.batch_size, self.device
        low = torch.tensor([0.0, 0.0, 0.0, -params.v_max, -params.v_max, -params.v_max])
        high = torch.tensor([params.box, params.box, params.box, params.v_max, params.v_max, params.v_max])
        self.observation_spec = Composite(
            state=Bounded(low.expand(*B, 6), high.expand(*B, 6), shape=(*B, 6), device=dev),
            target_x=Bounded(params.planes[0], params.planes[-1], shape=(*B, 1), device=dev),
            window_size=Bounded(0.0, params.box, shape=(*B, 2), device=dev),
            passed_windows=Bounded(0, dynamics.NUM_WINDOWS, shape=(*B, 1), dtype=torch.int64, device=dev),
            step_count=Bounded(0, params.max_steps, shape=(*B, 1), dtype=torch.int64, device=dev),
            event=Bounded(0, len(dynamics.EVENT_NAMES) - 1, shape=(*B, 1), dtype=torch.int64, device=dev),
            success=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            episode_reward=Unbounded(shape=(*B, 1), device=dev),
            shape=B,
            device=dev,
        )
        self.action_spec = Bounded(-params.action_bound, params.action_bound, shape=(*B, 3), device=dev)
        self.reward_spec = Unbounded(shape=(*B, 1), device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev),
            shape=B,
            device=dev,
        )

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
        if size.ndim == 0 or size.shape[-1] != 2:
            size = size.unsqueeze(-1).expand(*size.shape, 2)
        if env_ids is None:
            self._next_window[:] = size
        else:
            self._next_window[env_ids] = size

    @property
    def next_window_size(self) -> torch.Tensor:
        return self._next_window.clone()

    # --------------------------------------------------------------------------------- state access
    def get_task_state(self) -> dict:
        """Everything needed to continue the running episodes exactly (for checkpoints)."""
        s = self._state
        return {
            "task_state": {k: v.clone() for k, v in s._asdict().items()},
            "episode_reward": self._episode_reward.clone(),
            "next_window": self._next_window.clone(),
            "rng": self.rng.get_state(),
        }

    def set_task_state(self, saved: dict) -> None:
        self._state = dynamics.TaskState(**{k: v.to(self.device) for k, v in saved["task_state"].items()})
        self._episode_reward = saved["episode_reward"].to(self.device)
        self._next_window = saved["next_window"].to(self.device)
        self.rng.set_state(saved["rng"])

    # ------------------------------------------------------------------------------------ reset/step
    def _observation(self, event: torch.Tensor, success: torch.Tensor) -> dict:
        return observation_outputs(self._state, self._episode_reward, event, success, self.params)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        noise = torch.randn((self.num_envs, 5), generator=self.rng, device=self.device, dtype=torch.float32)
        if mask is None:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        # only the masked rows start a new episode
        self._state, self._episode_reward, outputs = self._reset_transition(
            self._state, self._episode_reward, mask, self._next_window, noise, self.params
        )
        return TensorDict(outputs, batch_size=self.batch_size, device=self.device)

    def _reset_outputs(self) -> dict:
        return reset_outputs(self._state, self._episode_reward, self.params)

    def reset_all(self) -> dict:
        """Start a new episode in every row; returns the reset outputs as plain tensors (what ``reset()``
        puts in its tensordict). For lean loops that skip the tensordict machinery (the paper collector)."""
        self._state = dynamics.reset_state(self._next_window, self.params, self.rng)
        self._episode_reward = torch.zeros_like(self._episode_reward)
        return self._reset_outputs()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return TensorDict(self.step_outputs(tensordict.get("action")), batch_size=self.batch_size, device=self.device)

    def step_outputs(self, action: torch.Tensor, transition_fn=None) -> dict:
        """One step from an env-scale action; returns the step outputs as plain tensors (what ``_step`` puts
        in its tensordict). ``transition_fn`` replaces :func:`transition` by an equivalent (a compiled one,
        possibly adding outputs)."""
        if self.validate_actions:
            dynamics.check_action(action, self.num_envs)
        self._state, self._episode_reward, outputs = (transition_fn or self._transition)(
            self._state, self._episode_reward, action, self.params
        )
        return outputs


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
) -> tuple[dynamics.TaskState, torch.Tensor, dict]:
    """New episodes (from ``noise``, as :func:`dynamics.reset_state`) in the rows where ``mask`` is set;
    returns ``(new state, new episode reward, reset outputs)``, the other rows' entries unchanged."""
    fresh = dynamics.start_state(window, noise, params)
    m2 = mask.unsqueeze(-1)
    merged = dynamics.TaskState(
        *(torch.where(m2 if old.ndim == 2 else mask, new, old) for old, new in zip(state, fresh))
    )
    episode_reward = torch.where(mask, 0.0, episode_reward)
    return merged, episode_reward, reset_outputs(merged, episode_reward, params)


def transition(
    state: dynamics.TaskState, episode_reward: torch.Tensor, action: torch.Tensor, params: dynamics.TaskParams
) -> tuple[dynamics.TaskState, torch.Tensor, dict]:
    """The env's whole step as one pure function: ``(new state, new episode reward, step outputs)``."""
    out = dynamics.step(state, action, params)
    episode_reward, outputs = step_outputs_of(out, episode_reward, params)
    return out.state, episode_reward, outputs


def step_outputs_of(out: dynamics.StepOutcome, episode_reward: torch.Tensor, params: dynamics.TaskParams) -> tuple:
    """``(new episode reward, step outputs)`` of a step's outcome: the observation entries of its new state, its
    reward, done flags and ending event (the paper env's and the task family env's)."""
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
