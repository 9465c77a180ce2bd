"""The window-flight task: tensor dynamics, the TorchRL env and its transforms, the gymnasium adapter."""

from __future__ import annotations

import torch
from torchrl.envs import CatTensors, Compose, TransformedEnv

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.bodies import action_bound_of
from uav_snn_rl.envs.curriculum import WindowCurriculum
from uav_snn_rl.envs.dynamics import EVENT_NAMES, TaskParams
from uav_snn_rl.envs.observations import CRITIC_OBSERVATION
from uav_snn_rl.envs.tasks import TaskConfig, is_paper, task_from
from uav_snn_rl.envs.torchrl_env import UAVTaskEnv, UAVWindowEnv
from uav_snn_rl.envs.transforms import FeatureNorm, TanhActionScaling, TaskObservationNorm

__all__ = [
    "CRITIC_OBSERVATION",
    "EVENT_NAMES",
    "FeatureNorm",
    "TaskConfig",
    "UAVTaskEnv",
    "is_paper",
    "task_from",
    "TaskParams",
    "TanhActionScaling",
    "TaskObservationNorm",
    "UAVWindowEnv",
    "WindowCurriculum",
    "dynamics",
    "make_env",
    "task_params",
]


def task_params(env_cfg) -> TaskParams:
    """The :class:`TaskParams` of an env config (a mapping, a dataclass or an OmegaConf node); keys that are
    not task parameters (``window_size``, ``device``) are left out."""
    if not isinstance(env_cfg, dict):
        from omegaconf import OmegaConf

        env_cfg = OmegaConf.to_container(OmegaConf.structured(env_cfg), resolve=True)
    fields = TaskParams.__dataclass_fields__
    return TaskParams(**{k: v for k, v in env_cfg.items() if k in fields})


def make_env(
    num_envs: int = 1,
    window_size: float = dynamics.FINAL_WINDOW_SIZE,
    seed: int | None = 0,
    device: torch.device | str = "cpu",
    task=None,
    ranges: str = "train",
    **overrides,
) -> TransformedEnv:
    """The agent's view of the task: ``"observation"`` is the normalised observation and ``"action"`` the raw
    (unbounded) action ``u``; the env receives ``action_bound * tanh(u)``.
    ``**overrides`` are :class:`TaskParams` fields (``dt``, ``v_max``, ``max_steps``, reward coefficients...) or
    :class:`UAVWindowEnv` options; ``compile_transition=True`` also compiles the paper observation's norm.
    ``task`` (a level name, mapping or :class:`TaskConfig`; None: the paper task) picks a level of the task
    family (``docs/task.md``) and ``ranges`` its ``"train"`` or ``"heldout"`` ranges. The observation part is
    a transform: the paper track's 6-D :class:`TaskObservationNorm`, a level's :class:`FeatureNorm` of its
    ``features`` (:func:`~uav_snn_rl.envs.observations.task_features`). ``body="quadrotor"`` (an override) flies
    the quadrotor: its features on every track (:class:`FeatureNorm`), its CTBR command scaled by ``tanh``.
    """
    base = UAVWindowEnv(num_envs, device, window_size, seed, task=task, ranges=ranges, **overrides)
    if not base.writes_features:  # the paper track flown by the point mass: the 6-D state
        norm = TaskObservationNorm(base.params, compile=bool(overrides.get("compile_transition", False)))
    else:
        norm = FeatureNorm(base.scale_vector)
    parts = [norm, TanhActionScaling(action_bound_of(base.body, base.params))]
    if base.privileged:  # the asymmetric critic's input: what the agent observes, then the privileged entry
        parts.insert(1, CatTensors(["observation", "privileged"], CRITIC_OBSERVATION, del_keys=False))
    return TransformedEnv(base, Compose(*parts))
