"""A trained policy outside the trainer: rebuild the actor of a checkpoint, or get a callable in one line.

policy = uav_snn_rl.load_policy("RUN/checkpoints/final.pt")
action = policy(state)      # raw state [x, y, z, vx, vy, vz] (numpy or torch, [6] or [B, 6]) -> env action
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type

from uav_snn_rl.checkpoint import load_checkpoint, load_state_checked
from uav_snn_rl.envs import DEFAULT_BODY, EnvSpec, TanhActionScaling, TaskParams, dynamics
from uav_snn_rl.envs.tasks import TaskConfig
from uav_snn_rl.models import make_actor


def checkpoint_task(data: dict) -> TaskConfig:
    """The level a checkpoint was trained on (the paper task for checkpoints older than the task family)."""
    return EnvSpec.from_checkpoint(data).task


def checkpoint_body(data: dict) -> str:
    """The body a checkpoint was trained with (the point mass for checkpoints older than the quadrotor)."""
    return EnvSpec.from_checkpoint(data).body


def load_actor(path: str):
    """``(actor, env spec, checkpoint dict)`` of a training checkpoint, the actor in eval mode; the spec
    (:meth:`EnvSpec.from_checkpoint`) is the env it was trained on: its physics, level, body, opening size."""
    from omegaconf import OmegaConf

    data = load_checkpoint(path)
    spec = EnvSpec.from_checkpoint(data)
    actor = make_actor(
        OmegaConf.create(data["model_config"]),
        action_dim=spec.action_dim,
        action_bound=spec.action_bound,
        in_features=spec.observation_width,
    )
    load_state_checked(actor, data["actor"], "actor", path)
    actor.eval()
    return actor, spec, data


class Policy:
    """Raw state -> env action (``action_bound * tanh(u)``), deterministic (the mean) unless told otherwise.

    Attributes: ``actor`` (the TorchRL actor), ``params`` (the task it was trained on), ``model_config``.
    The observation is the env's own normalisation. The target plane is the first one the UAV has not yet
    reached in x (during an episode that is the env's target: a plane crossed outside its opening ends the
    episode), so ``policy(obs)`` works on what ``gymnasium.make("UAVWindow-v0")`` returns.
    """

    def __init__(self, actor, params: TaskParams, model_config: dict, deterministic: bool = True):
        self.actor, self.params, self.model_config = actor, params, dict(model_config)
        self.deterministic = bool(deterministic)
        self._scaling = TanhActionScaling(params.action_bound)  # the env transform's own squash, made once

    def __call__(self, state):
        as_numpy = not isinstance(state, torch.Tensor)
        single = np.ndim(state) == 1
        obs = self.observation(state)
        mode = InteractionType.DETERMINISTIC if self.deterministic else InteractionType.RANDOM
        with torch.no_grad(), set_interaction_type(mode):
            u = self.actor(TensorDict({"observation": obs}, batch_size=obs.shape[:1]))["action"]
        action = self._scaling.squash(u)
        action = action[0] if single else action
        return action.numpy() if as_numpy else action

    def observation(self, state) -> torch.Tensor:
        """The agent's ``[B, 6]`` observation of raw states (``[6]`` or ``[B, 6]``), as the env computes it."""
        raw = torch.as_tensor(
            np.asarray(state, dtype=np.float32) if not isinstance(state, torch.Tensor) else state, dtype=torch.float32
        )
        if raw.ndim not in (1, 2) or raw.shape[-1] != 6:
            raise ValueError(f"state must have shape [6] or [B, 6] (x, y, z, vx, vy, vz), got {tuple(raw.shape)}")
        raw = raw.reshape(-1, 6)
        planes = torch.tensor(self.params.planes, dtype=torch.float32)
        target = (raw[:, :1] >= planes).sum(-1)  # windows already behind the UAV
        return dynamics.observation_from_raw(raw, dynamics.target_plane(target, self.params), self.params)


def load_policy(path: str, deterministic: bool = True) -> Policy:
    """The policy of a training checkpoint as a callable: raw state -> env action."""
    actor, spec, data = load_actor(path)
    if spec.body != DEFAULT_BODY:
        raise ValueError(
            f"{path} flies body={spec.body!r}: load_policy maps the point mass's raw states; feed the "
            "env's 'observation' to load_actor(path)[0]"
        )
    if not spec.is_paper:
        raise ValueError(
            f"{path} was trained on task={spec.task.name!r}: load_policy maps raw states of the paper "
            "task; for a level, feed the env's 'observation' to load_actor(path)[0]"
        )
    return Policy(actor, spec.params, data["model_config"], deterministic)
