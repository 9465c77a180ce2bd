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
from uav_snn_rl.envs import TanhActionScaling, TaskParams, dynamics, is_paper, task_from, task_params
from uav_snn_rl.envs.bodies import action_bound_of, body_of
from uav_snn_rl.envs.tasks import TaskConfig, feature_count
from uav_snn_rl.models import make_actor


def checkpoint_task(data: dict) -> TaskConfig:
    """The level a checkpoint was trained on (the paper task for checkpoints older than the task family)."""
    return task_from(data.get("task_config"))


def checkpoint_body(data: dict) -> str:
    """The body a checkpoint was trained with (the point mass for checkpoints older than the quadrotor)."""
    return str(dict(data.get("config") or {}).get("body", dynamics.PointMass.name))


def observation_width(task: TaskConfig, body) -> int:
    """Width of the agent's observation: the level's features (6 on the paper task) and what the body adds."""
    return feature_count(task) + getattr(body, "extra_features", 0)


def load_actor(path: str):
    """``(actor, task params, checkpoint dict)`` of a training checkpoint, the actor in eval mode; the level
    it was trained on is :func:`checkpoint_task` of the dict, its body :func:`checkpoint_body`."""
    from omegaconf import OmegaConf

    data = load_checkpoint(path)
    params = task_params(dict(data["env_config"]))
    body = body_of(checkpoint_body(data))
    in_features = observation_width(checkpoint_task(data), body)
    actor = make_actor(
        OmegaConf.create(data["model_config"]),
        action_dim=body.action_dim,
        action_bound=action_bound_of(body, params),
        in_features=in_features,
    )
    load_state_checked(actor, data["actor"], "actor", path)
    actor.eval()
    return actor, params, data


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
    actor, params, data = load_actor(path)
    if checkpoint_body(data) != dynamics.PointMass.name:
        raise ValueError(
            f"{path} flies body={checkpoint_body(data)!r}: load_policy maps the point mass's raw states; feed the "
            "env's 'observation' to load_actor(path)[0]"
        )
    if not is_paper(checkpoint_task(data)):
        raise ValueError(
            f"{path} was trained on task={checkpoint_task(data).name!r}: load_policy maps raw states of the paper "
            "task; for a level, feed the env's 'observation' to load_actor(path)[0]"
        )
    return Policy(actor, params, data["model_config"], deterministic)
