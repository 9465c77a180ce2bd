"""The window-flight task: tensor dynamics, the TorchRL env and its transforms, the gymnasium adapter."""

from __future__ import annotations

import torch
from torchrl.envs import TransformedEnv

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.curriculum import WindowCurriculum
from uav_snn_rl.envs.dynamics import EVENT_NAMES, TaskParams
from uav_snn_rl.envs.observations import CRITIC_OBSERVATION
from uav_snn_rl.envs.spec import DEFAULT_BODY, EnvSpec, build_env, task_params
from uav_snn_rl.envs.tasks import TaskConfig, is_paper, task_from
from uav_snn_rl.envs.torchrl_env import UAVTaskEnv, UAVWindowEnv
from uav_snn_rl.envs.transforms import FeatureNorm, TanhActionScaling, TaskObservationNorm

__all__ = [
    "CRITIC_OBSERVATION",
    "DEFAULT_BODY",
    "EnvSpec",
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
    :meth:`EnvSpec.make_env` builds the same env from one :class:`EnvSpec` (its fields as these arguments).
    """
    return build_env(num_envs, window_size, seed, device, task, ranges, **overrides)
