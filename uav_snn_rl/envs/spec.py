"""What defines an env, as one frozen object: :class:`EnvSpec`.

Physics (:class:`TaskParams`), level (a validated :class:`TaskConfig`; the paper task is a level too), body (by
name), the range set episodes are drawn from (``train`` or ``heldout``), the opening size, and the options only
the training env has (failure replay, edge draws, the privileged critic entry). It is built once from the Hydra
config (:meth:`EnvSpec.from_config`) or from a checkpoint (:meth:`EnvSpec.from_checkpoint`, with the overrides
an evaluation may give), checked in its constructor: every rule that ties two of its fields lives here, worded
by :func:`~uav_snn_rl.envs.refusals.refuse`. :meth:`EnvSpec.make_env` builds the agent's view of it, the env
:func:`~uav_snn_rl.envs.make_env` builds (the same constructor call).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from torchrl.envs import CatTensors, Compose, TransformedEnv

from uav_snn_rl.envs.bodies import DEFAULT_BODY, action_bound_of, body_of
from uav_snn_rl.envs.dynamics import FINAL_WINDOW_SIZE, TaskParams
from uav_snn_rl.envs.observations import CRITIC_OBSERVATION
from uav_snn_rl.envs.refusals import refuse, require
from uav_snn_rl.envs.tasks import RANGE_SETS, TaskConfig, feature_count, is_paper, level_task, task_from
from uav_snn_rl.envs.torchrl_env import UAVWindowEnv
from uav_snn_rl.envs.transforms import FeatureNorm, TanhActionScaling, TaskObservationNorm

# the fields only the training env reads (evaluation envs are built without them), with their defaults
TRAINING_OPTIONS = {"replay_failed": 0.0, "replay_size": 4096, "edge_power": 1.0, "privileged": False}


def task_params(env_cfg) -> TaskParams:
    """The :class:`TaskParams` of an env config (a mapping, a dataclass or an OmegaConf node); keys that are
    not task parameters (``window_size``, ``device``) are left out."""
    if not isinstance(env_cfg, dict):
        from omegaconf import OmegaConf

        env_cfg = OmegaConf.to_container(OmegaConf.structured(env_cfg), resolve=True)
    names = TaskParams.__dataclass_fields__
    return TaskParams(**{k: v for k, v in env_cfg.items() if k in names})


@dataclass(frozen=True)
class EnvSpec:
    """One env's definition (see the module docstring); ``task`` may be given as a level name or mapping (it
    is kept as the validated :class:`TaskConfig`). Refused in one line naming the config key when two fields
    do not go together."""

    params: TaskParams = field(default_factory=TaskParams)  # env.*: the physics, rewards, the paper track
    task: Any = None  # task.*: the level (None or "paper": the paper task)
    body: str = DEFAULT_BODY  # body=: point_mass | quadrotor | x500
    ranges: str = "train"  # the level's range set episodes are drawn from: train | heldout
    window_size: float = FINAL_WINDOW_SIZE  # env.window_size: the opening size of the task proper
    replay_failed: float = 0.0  # curriculum.replay_failed (training only)
    replay_size: int = 4096  # curriculum.replay_size (training only)
    edge_power: float = 1.0  # curriculum.edge_power (training only)
    privileged: bool = False  # model.critic_input=privileged: the critic's privileged entry (training only)

    def __post_init__(self):
        object.__setattr__(self, "task", task_from(self.task))  # where a level enters: validated once
        if not isinstance(self.params, TaskParams):
            raise TypeError(f"EnvSpec.params must be a TaskParams, got {type(self.params).__name__}")
        body_of(self.body)  # an unknown body, in one line
        require(self.ranges in RANGE_SETS, "ranges", self.ranges, f"one of {', '.join(RANGE_SETS)}")
        self._check_level()
        self._check_window_size()
        self._check_training_options()
        object.__setattr__(self, "window_size", float(self.window_size))

    def _check_level(self) -> None:
        task = self.task
        if not is_paper(task):
            level_task(task, self.params)  # the env.* keys a level cannot apply
        body_of(self.body).check_level(None if is_paper(task) else task)  # the levels the body can observe

    def _check_window_size(self) -> None:
        """The opening size: inside the box, and 20 with a fixed track (the curriculum scales drawn layouts only)."""
        w, box = self.window_size, self.params.box
        ok = not isinstance(w, bool) and isinstance(w, (int, float)) and 0 < w <= box
        require(ok, "env.window_size", w, f"in (0, {box}] (the box)")
        require(self.task.track is None or w == FINAL_WINDOW_SIZE, "env.window_size", w, "20 with task.track")

    def _check_training_options(self) -> None:
        paper, fixed = is_paper(self.task), self.task.track is not None
        replay, edge = self.replay_failed, self.edge_power
        require(0 <= replay <= 1, "curriculum.replay_failed", replay, "in [0, 1]")
        require(self.replay_size >= 1, "curriculum.replay_size", self.replay_size, ">= 1")
        require(0 < edge <= 1, "curriculum.edge_power", edge, "in (0, 1] (1: uniform)")
        require(replay == 0 or not paper, "curriculum.replay_failed", replay, "0 with task=paper (one layout)")
        require(replay == 0 or not fixed, "curriculum.replay_failed", replay, "0 with task.track (one layout)")
        require(edge == 1 or not paper, "curriculum.edge_power", edge, "1 with task=paper (one layout)")
        require(edge == 1 or not fixed, "curriculum.edge_power", edge, "1 with task.track (one layout)")
        rule = "observation with task=paper"
        require(not self.privileged or not paper, "model.critic_input", "privileged", rule)

    # ------------------------------------------------------------------------------------ constructors
    @classmethod
    def from_config(cls, cfg) -> EnvSpec:
        """The training env of a Hydra config (``env``, ``task``, ``body``, ``curriculum``, ``model``): its
        training ranges, its final opening size ``env.window_size``."""
        from omegaconf import OmegaConf

        curriculum = cfg.curriculum
        return cls(
            params=task_params(OmegaConf.to_container(cfg.env, resolve=True)),
            task=cfg.task,
            body=cfg.body,
            window_size=cfg.env.window_size,
            replay_failed=curriculum.replay_failed,
            replay_size=curriculum.replay_size,
            edge_power=curriculum.edge_power,
            privileged=cfg.model.critic_input == "privileged",
        )

    @classmethod
    def from_records(cls, env_config: dict, task_config, config: dict | None = None, **overrides) -> EnvSpec:
        """The env a checkpoint's (or an exported graph's) records describe: ``env_config`` (env.*),
        ``task_config`` (task.*; None: the paper task) and the run's ``config`` (its body, curriculum, model);
        then an evaluation's ``overrides`` (:meth:`overridden`)."""
        config = dict(config or {})
        curriculum, model = dict(config.get("curriculum") or {}), dict(config.get("model") or {})
        stored = cls(
            params=task_params(dict(env_config)),
            task=task_config,
            body=str(config.get("body") or DEFAULT_BODY),  # older checkpoints: the point mass
            window_size=dict(env_config).get("window_size", FINAL_WINDOW_SIZE),
            **{k: curriculum.get(k, v) for k, v in TRAINING_OPTIONS.items() if k != "privileged"},
            privileged=model.get("critic_input") == "privileged",
        )
        return stored.overridden(**overrides)

    @classmethod
    def from_checkpoint(cls, data_or_path, **overrides) -> EnvSpec:
        """The env a training checkpoint (a path or its loaded dict) was trained on, then ``overrides``: a level
        (``task``: a name, a full level or a mapping of ``task.*`` keys applied to the stored level), ``ranges``,
        ``body``, ``window_size``; None leaves the stored value. An override applies when the checkpoint's
        policy can read it (the same observation width and action), else it is refused in one line naming the
        key; the stored level is the default, never a silent winner."""
        data = data_or_path
        if not isinstance(data, dict):
            from uav_snn_rl.checkpoint import load_checkpoint

            data = load_checkpoint(data_or_path)
        return cls.from_records(data["env_config"], data.get("task_config"), data.get("config"), **overrides)

    def overridden(self, task=None, ranges=None, body=None, window_size=None) -> EnvSpec:
        """This spec with an evaluation's overrides (None: kept), refused unless a policy of this spec reads
        the result (see :meth:`from_checkpoint`)."""
        changes = {k: v for k, v in (("ranges", ranges), ("body", body), ("window_size", window_size)) if v is not None}
        if task is not None:
            changes["task"] = self._level_of(task)
        if not changes:
            return self
        out = dataclasses.replace(self, **changes)
        self.check_policy_reads(out)
        return out

    def _level_of(self, task) -> TaskConfig:
        """A level given on evaluation: a name or a complete level as is; a mapping without ``name`` applied
        key by key to this spec's level (its ``train``/``heldout`` ranges merged key by key)."""
        if isinstance(task, (str, TaskConfig)):
            return task_from(task)
        if not isinstance(task, dict):
            from omegaconf import OmegaConf

            task = OmegaConf.to_container(task, resolve=True)
        if "name" in task:
            return task_from(task)
        base = dataclasses.asdict(self.task)
        for key, value in task.items():
            base[key] = {**base[key], **value} if key in RANGE_SETS and isinstance(value, dict) else value
        return task_from(base)

    def check_policy_reads(self, other: EnvSpec) -> None:
        """Refuse ``other`` in one line naming the key unless a policy trained on this spec reads its
        observation and writes its action (the same width of both)."""
        if other.body_model.action_dim != self.body_model.action_dim:
            rule = f"a body with {self.body_model.action_dim} action dimensions like the policy's (body={self.body})"
            refuse("body", other.body, rule)
        if other.observation_width == self.observation_width:
            return
        key, value = "task", other.task.name
        for name in ("name", "observation", "observe_next"):
            if getattr(other.task, name) != getattr(self.task, name):
                key, value = ("task" if name == "name" else f"task.{name}"), getattr(other.task, name)
                break
        else:
            if other.body != self.body:
                key, value = "body", other.body
        rule = (
            f"what the policy reads: {self.observation_width} features (trained on task={self.task.name!r}, "
            f"body={self.body}), not {other.observation_width}"
        )
        refuse(key, value, rule)

    # ------------------------------------------------------------------------------------ what it is
    @property
    def is_paper(self) -> bool:
        return is_paper(self.task)

    @property
    def body_model(self):
        """The body object (:func:`~uav_snn_rl.envs.bodies.body_of`)."""
        return body_of(self.body)

    @property
    def action_dim(self) -> int:
        return int(self.body_model.action_dim)

    @property
    def action_bound(self) -> float:
        return action_bound_of(self.body_model, self.params)

    @property
    def observation_width(self) -> int:
        """Width of the agent's observation: the level's features (6 on the paper task) and what the body adds."""
        return feature_count(self.task) + getattr(self.body_model, "extra_features", 0)

    @property
    def has_teacher(self) -> bool:
        """A reference controller to imitate: a level's layout planner, or a quadrotor's on any track (the
        paper point mass has none: the paper's protocol)."""
        return not (self.is_paper and self.body == DEFAULT_BODY)

    def evaluation(self, ranges: str | None = None) -> EnvSpec:
        """The spec an evaluation flies: without the training-only options, on ``ranges`` (None: this one's)."""
        return dataclasses.replace(self, **TRAINING_OPTIONS, ranges=self.ranges if ranges is None else ranges)

    def training_options(self) -> dict:
        """The training-only options that differ from their defaults, as the env's keywords."""
        out = {}
        if self.replay_failed > 0:
            out.update(replay_failed=self.replay_failed, replay_size=self.replay_size)
        if self.edge_power != 1:
            out["edge_power"] = self.edge_power
        if self.privileged:
            out["privileged"] = True
        return out

    def make_env(self, num_envs: int = 1, seed: int | None = 0, device="cpu", window_size=None, **runtime_options):
        """The agent's view of this env (:func:`~uav_snn_rl.envs.make_env`'s): ``num_envs`` rows, seeded,
        on ``device``, at ``window_size`` (None: the spec's opening size; the curriculum's first size when
        training); ``runtime_options`` are :class:`UAVWindowEnv` options that never change a result
        (``compile_transition``, ``validate_actions``)."""
        window = self.window_size if window_size is None else window_size
        options = dict(params=self.params, body=self.body, **self.training_options(), **runtime_options)
        return build_env(num_envs, window, seed, device, self.task, self.ranges, **options)


def build_env(num_envs, window_size, seed, device, task, ranges, **overrides) -> TransformedEnv:
    """:func:`~uav_snn_rl.envs.make_env`'s body: :class:`UAVWindowEnv` and the agent's transforms."""
    base = UAVWindowEnv(num_envs, device, window_size, seed, task=task, ranges=ranges, **overrides)
    if not base.writes_features:  # the paper track flown by the point mass: the 6-D state
        norm = TaskObservationNorm(base.params, compile=bool(overrides.get("compile_transition", False)))
    else:
        norm = FeatureNorm(base.scale_vector)
    parts = [norm, TanhActionScaling(action_bound_of(base.body, base.params))]
    if base.privileged:  # the asymmetric critic's input: what the agent observes, then the privileged entry
        parts.insert(1, CatTensors(["observation", "privileged"], CRITIC_OBSERVATION, del_keys=False))
    return TransformedEnv(base, Compose(*parts))


__all__ = ["DEFAULT_BODY", "EnvSpec", "build_env", "task_params"]
