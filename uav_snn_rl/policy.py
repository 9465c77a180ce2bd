"""A trained policy outside the trainer: rebuild the actor of a checkpoint, or get a callable in one line.

policy = uav_snn_rl.load_policy("RUN/checkpoints/final.pt")   # any level, any body
env = gymnasium.make("UAVWindow-v0", **policy.env_kwargs)     # the env it was trained on, in physical units
action = policy(obs)          # what that env returns (numpy or torch, one or a batch) -> the body's action

``policy.expects`` says what it reads: the paper point mass's raw state ``[x, y, z, vx, vy, vz]``, or (a level, a
quadrotor) the env's features in physical units, the TorchRL env's ``features`` entry and what
``gymnasium.make("UAVWindow-v0")`` returns; ``load_policy(path, normalized=True)`` reads the agent's normalised
observation instead (``normalize_obs=True``, the TorchRL env's ``observation``). ``policy.act`` is a TorchRL actor
over a tensordict of the agent's view (``env.rollout(n, policy.act)`` on ``policy.spec.make_env()``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import InteractionType, set_interaction_type

from uav_snn_rl.checkpoint import load_checkpoint, load_state_checked
from uav_snn_rl.envs import DEFAULT_BODY, EnvSpec, TanhActionScaling, TaskParams, dynamics
from uav_snn_rl.envs.tasks import TaskConfig
from uav_snn_rl.envs.tracks import track_for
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
    data = load_checkpoint(path)
    actor, spec = _actor_of(data, path)
    return actor, spec, data


def _actor_of(data: dict, path: str):
    from omegaconf import OmegaConf

    spec = EnvSpec.from_checkpoint(data)
    actor = make_actor(
        OmegaConf.create(data["model_config"]),
        action_dim=spec.action_dim,
        action_bound=spec.action_bound,
        in_features=spec.observation_width,
    )
    load_state_checked(actor, data["actor"], "actor", path)
    actor.eval()
    return actor, spec


def feature_scale(spec: EnvSpec) -> torch.Tensor:
    """What the env divides its features by (the env's own ``scale_vector``: the track's scale, then the body's)."""
    return spec.body_model.feature_scale(track_for(spec.task, spec.params, 1, "cpu").feature_scale(spec.params))


class Policy:
    """What the env returns -> the body's action (``action_bound * tanh(u)``), deterministic (the mean) unless
    told otherwise; see the module docstring.

    Attributes: ``actor`` (the TorchRL actor, raw action ``u``), ``spec`` (the :class:`EnvSpec` it was trained
    on), ``params`` (its physics), ``model_config``, ``normalized`` (reads the normalised observation),
    ``expects`` (what it reads, in words), ``observation_width``, ``action_dim``, ``action_bound`` (the body's:
    0.7 for the point mass, 1 for a quadrotor's command), ``env_kwargs`` (``gymnasium.make``'s keywords for its env).
    On the paper point mass the target plane is the first one the UAV has not yet reached in x (during an episode
    that is the env's target: a plane crossed outside its opening ends the episode).
    """

    def __init__(self, actor, spec: EnvSpec, model_config: dict, deterministic: bool = True, normalized=False):
        if not isinstance(normalized, (bool, np.bool_)):
            raise ValueError(f"normalized must be True or False, got {normalized!r}")
        self.actor, self.spec, self.params, self.model_config = actor, spec, spec.params, dict(model_config)
        self.deterministic, self.normalized = bool(deterministic), bool(normalized)
        self.observation_width, self.action_dim = spec.observation_width, spec.action_dim
        self.action_bound = spec.action_bound
        self._raw_state = spec.is_paper and spec.body == DEFAULT_BODY  # the paper point mass: no features
        self._scale = None if self._raw_state else feature_scale(spec)
        self._scaling = TanhActionScaling(self.action_bound)  # the env transform's own squash, made once

    @property
    def expects(self) -> str:
        """What ``policy(obs)`` reads, in words."""
        n = self.observation_width
        if self.normalized:
            return f"the agent's normalised observation ({n} values: normalize_obs=True, the TorchRL 'observation')"
        if self._raw_state:
            return "the raw state [x, y, z, vx, vy, vz] (normalize_obs=False)"
        return f"the env's features in physical units ({n} values: normalize_obs=False, the TorchRL 'features')"

    @property
    def env_kwargs(self) -> dict:
        """``gymnasium.make("UAVWindow-v0", **env_kwargs)``: the env it was trained on (its level, body, physics
        and opening size), with ``normalize_obs`` matching what the policy reads; add ``ranges="heldout"`` to fly
        the held-out ranges as ``uav-snn-eval`` does."""
        spec, default = self.spec, TaskParams()
        physics = {
            f.name: getattr(spec.params, f.name)
            for f in dataclasses.fields(TaskParams)
            if getattr(spec.params, f.name) != getattr(default, f.name)
        }
        task = None if spec.is_paper else spec.task
        return dict(task=task, body=spec.body, window_size=spec.window_size, normalize_obs=self.normalized, **physics)

    def __call__(self, obs):
        as_numpy = not isinstance(obs, torch.Tensor)
        single = np.ndim(obs) == 1
        u = self._raw_action(self.observation(obs))
        action = self._scaling.squash(u)
        action = action[0] if single else action
        return action.numpy() if as_numpy else action

    def act(self, tensordict: TensorDictBase) -> TensorDictBase:
        """A TorchRL actor: the tensordict's ``observation`` (the agent's view, already normalised by the env's
        transform) -> its ``action``, the raw ``u`` the env's tanh scaling squashes (as the actor writes it)."""
        tensordict.set("action", self._raw_action(tensordict.get("observation")))
        return tensordict

    def _raw_action(self, obs: torch.Tensor) -> torch.Tensor:
        mode = InteractionType.DETERMINISTIC if self.deterministic else InteractionType.RANDOM
        with torch.no_grad(), set_interaction_type(mode):
            return self.actor(TensorDict({"observation": obs}, batch_size=obs.shape[:-1]))["action"]

    def observation(self, obs) -> torch.Tensor:
        """The agent's ``[B, n]`` observation of what the env returns (``[n]`` or ``[B, n]``), as the env makes it."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32) if not isinstance(obs, torch.Tensor) else obs)
        x = x.to(torch.float32)
        n = self.observation_width
        if x.ndim not in (1, 2) or x.shape[-1] != n:
            raise ValueError(f"the policy reads {self.expects}: shape [{n}] or [B, {n}], got {tuple(x.shape)}")
        x = x.reshape(-1, n)
        if self.normalized:
            return x
        if self._scale is not None:
            return dynamics.normalize_features(x, self._scale)
        planes = torch.tensor(self.params.planes, dtype=torch.float32)
        target = (x[:, :1] >= planes).sum(-1)  # windows already behind the UAV
        return dynamics.observation_from_raw(x, dynamics.target_plane(target, self.params), self.params)


def load_policy(path: str, deterministic: bool = True, normalized: bool = False) -> Policy:
    """The policy of a training checkpoint as a callable: what its env returns -> the body's action (physical
    units by default; ``normalized=True``: the agent's normalised observation). Any level and body; a stateful
    (``model.memory``) actor is refused in one line."""
    data = load_checkpoint(path)
    memory = dict(data["model_config"]).get("memory", "none")
    if memory != "none":
        raise ValueError(f"{path} has model.memory={memory!r}: load_policy flies stateless actors only (memory=none)")
    actor, spec = _actor_of(data, path)
    return Policy(actor, spec, data["model_config"], deterministic, normalized)
