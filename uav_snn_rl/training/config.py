"""Typed config schema (registered in Hydra's ConfigStore) and start-up validation.

A misspelt key or a value of the wrong type is rejected by OmegaConf's struct mode; values with a domain
(window size, dt, gamma, ...) are checked by :func:`validate`, which names the key, the value and the range.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from hydra.core.config_store import ConfigStore

from uav_snn_rl.envs.config import EnvConfig
from uav_snn_rl.envs.curriculum import WindowCurriculum
from uav_snn_rl.envs.refusals import require
from uav_snn_rl.envs.spec import DEFAULT_BODY, EnvSpec
from uav_snn_rl.envs.tasks import RANGE_SETS, TaskConfig
from uav_snn_rl.evaluation.evaluate import EVAL_EPISODES
from uav_snn_rl.models.config import (
    BACKENDS,
    CRITIC_INPUTS,
    HEAD_RESETS,
    INFERENCE_MODES,
    KERNELS,
    MEMORY,
    MODELS,
    ModelConfig,
)
from uav_snn_rl.objectives.returns import ADVANTAGE_STATS, ADVANTAGES, BATCH_CUTS
from uav_snn_rl.runtime import device_problem

COLLECTOR_KINDS = ("episode", "vector")  # one whole episode per update (paper) | TorchRL Collector, many envs
LR_SCHEDULES = ("constant", "linear", "adaptive")
MIRRORS = ("none", "y", "z", "yz")  # algorithm.mirror: the symmetry copies of each batch (training/symmetry.py)
LOGGERS = ("wandb", "csv", "none")
RESUME_WORDS = ("false", "true", "auto")  # beside the path of a checkpoint; auto: see uav_snn_rl/cli/train.py


@dataclass
class CurriculumConfig:
    enabled: bool = WindowCurriculum.enabled  # False: every episode uses env.window_size
    start: float = WindowCurriculum.start  # opening size of the first episode (paper: 60)
    warmup: int = WindowCurriculum.warmup  # episodes over which the size shrinks linearly to env.window_size (800)
    replay_failed: float = 0.0  # a level's training episode flies a recently failed layout with this probability
    replay_size: int = 4096  # how many recently failed layouts are kept for replay (a ring)
    edge_power: float = 1.0  # < 1: a level's training draws pushed toward its training ranges' ends (1: uniform)


@dataclass
class AlgorithmConfig:
    gamma: float = 0.99  # discount
    reward_scale: float = 1.0  # rewards x this before returns: the critic learns values in these units (paper: 1)
    actor_lr: float = 3e-4  # Adam, actor
    critic_lr: float = 1e-3  # Adam, critic
    clip_epsilon: float = 0.2  # PPO ratio clip
    epochs: int = 10  # PPO epochs per update
    minibatch_size: int = 0  # 0: the whole batch each epoch (the paper)
    target_kl: float = 0.0  # stop an update's epochs once one ends with mean k3 KL (approx_kl_k3) above this (0: off)
    critic_after_kl_stop: bool = False  # when target_kl stops the actor, the critic still runs all `epochs` alone
    lr_schedule: str = "constant"  # constant | linear (to 0 over the budget, CleanRL) | adaptive (rl_games: KL-steered)
    kl_target: float = 0.01  # adaptive: lrs /1.5 when a minibatch's k3 KL > 2x this, x1.5 (up to the set lr) when < 1/2
    entropy_coeff: float = 0.0005  # entropy bonus
    final_max_std: float = 0.0  # > 0: the policy's std cap falls linearly from model.max_std to this over the budget
    critic_coeff: float = 0.5  # value-loss weight (squared error)
    max_grad_norm: float = 1.0  # grad-norm clip, per network
    advantage: str = "mc"  # mc (Monte Carlo return) | gae
    gae_lambda: float = 0.95  # only for advantage=gae
    batch_cut: str = "bootstrap"  # where a batch cuts an episode: bootstrap (from the critic) | drop
    normalize_advantage: bool = True  # by the moments of advantage_stats (batch: the episode in the paper protocol)
    advantage_stats: str = "batch"  # batch: this batch's mean/std | running: moving averages over updates
    advantage_decay: float = 0.99  # running: the moving averages' decay per update (memory ~1/(1-decay) updates)
    min_update_steps: int = 2  # batches shorter than this skip the update (the paper)
    mirror: str = "none"  # none | y | z | yz: each update also trains on the batch mirrored in y, z (yz: y, z, both)
    chunk_length: int = 16  # model.memory, vector collector: decisions per truncated-BPTT chunk (0: a whole batch row)


@dataclass
class CollectorConfig:
    kind: str = "episode"  # episode: one complete episode per update (paper) | vector: torchrl Collector
    num_envs: int = 1  # environments in the batched env
    frames_per_batch: int = 0  # vector collector only: frames per update (num_envs * steps)


@dataclass
class TrainConfig:
    episodes: int = 3000  # stop after this many finished episodes
    max_frames: int = 0  # also stop at the end of the batch (or imitation round) reaching this many frames (0: none)
    checkpoint_every: int = 100  # episodes between checkpoints (checkpoints/last.pt)
    eval_every: int = 0  # vector collector: updates between deterministic evaluations (0: none)
    eval_episodes: int = EVAL_EPISODES  # episodes per periodic evaluation (and per final evaluation)
    eval_ranges: str = "heldout"  # task family: evaluate on the level's train or (wider) heldout ranges
    final_eval: bool = True  # evaluate final.pt deterministically at the end into RUN/eval.json (as uav-snn-eval)
    video: int = 8  # after the final evaluation: RUN/flights.gif of this many of its flights (0: none)
    progress: bool = True  # show a progress bar
    report: bool = True  # write the report when training ends


@dataclass
class RuntimeConfig:
    """How a run executes, never what it computes: a resumed run may change any of these."""

    threads: int = 0  # torch threads (0: leave torch's default)
    tune_malloc: bool = True  # keep large blocks in glibc's heap (big-batch SNN passes ~30% faster; Linux only)
    kernel: str = KERNELS[0]  # SNN LIF loop: native (C, one call per layer) | torch | auto (native if it builds)
    inference: str = INFERENCE_MODES[0]  # SNN no-grad forward: event (native, row by row) | dense; the same bits
    compile: bool = False  # torch.compile the network bodies' per-decision inference (after a one-time compile)
    lean: bool = True  # episode collector: plain tensor loop, bit-equal to env.rollout (false: env.rollout)
    compile_dynamics: bool = True  # episode collector: torch.compile the env step for the lean loop


@dataclass
class ImitationConfig:
    """DAgger from the layout planner before PPO (training/imitation.py); a level of the task family, or any
    track with body=quadrotor (its reference controller flies the paper's layout too)."""

    rounds: int = 0  # DAgger rounds before PPO (0: off); round 0 flies the planner, later rounds the student
    steps: int = 100  # env steps per round, every row of the batched env (collector.num_envs x steps frames)
    epochs: int = 10  # passes over the labels so far after each round
    minibatch_size: int = 4096  # labels per Adam step
    lr: float = 1e-3  # Adam, the actor's negative log-likelihood of the planner's raw action
    keep: int = 400_000  # labels kept for the fit (the newest)
    critic_warmup: int = 4  # PPO updates after imitation in which only the critic learns (the actor stays)
    anchor: float = 0.0  # > 0: PPO's actor loss adds this x the teacher's NLL on each minibatch's states (0: off)


@dataclass
class LoggerConfig:
    name: str = "wandb"  # wandb (offline files) | csv | none
    project: str = "uav-snn-rl"  # W&B project name
    mode: str = "offline"  # W&B mode: offline (never touches the network; `wandb sync` later) | online | disabled
    group: Optional[str] = None  # W&B group (sweeps set it)


@dataclass
class Config:
    seed: int = 7  # seeds torch, numpy, python and the env
    resume: Any = False  # false | true (continue this run dir) | auto (skip if finished, else resume or start) | PATH
    experiment_name: str = "paper"  # set by the experiment group; names the output folder
    env: EnvConfig = field(default_factory=EnvConfig)
    task: TaskConfig = field(default_factory=TaskConfig)  # the level of the task family (conf/task/, docs/task.md)
    body: str = DEFAULT_BODY  # the env's body: point_mass (the paper's) | quadrotor (Crazyflie) | x500 (docs/task.md)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)


def register_configs() -> None:
    """Put the schema in Hydra's ConfigStore as ``base_config`` (conf/config.yaml's first default). Done when
    this module is imported, so composing ``uav_snn_rl.conf`` with Hydra's own API works after that import."""
    ConfigStore.instance().store(name="base_config", node=Config)


register_configs()


class ConfigError(ValueError):
    """A user error in the configuration: reported as one line, no traceback."""


def _check(ok: bool, key: str, value, rule: str) -> None:
    require(ok, key, value, rule, ConfigError)  # the one wording of a refusal (envs/refusals.py)


def validate(cfg) -> EnvSpec:
    """Every value with a domain, checked before any work; no key the schema does not know. Returns the env the
    config defines (its :class:`EnvSpec`, whose constructor checks the rules between the env's own fields)."""
    from uav_snn_rl.training.config_keys import check_known_keys

    check_known_keys(cfg, Config, ConfigError)
    _validate_resume(cfg.resume)
    _validate_env(cfg.env, cfg.curriculum)
    _choice(cfg.body, "body", tuple(body_names()))
    _validate_model(cfg.model)
    spec = _validate_task(cfg)
    _validate_algorithm(cfg.algorithm)
    _validate_imitation(cfg.imitation)
    final_max_std, model = cfg.algorithm.final_max_std, cfg.model
    _check(
        final_max_std == 0 or model.min_std <= final_max_std <= model.max_std,
        "algorithm.final_max_std",
        final_max_std,
        f"0 or in [model.min_std={model.min_std}, model.max_std={model.max_std}]",
    )
    _validate_collector(cfg.collector)
    _validate_memory(cfg)  # after the collector's: the chunks divide its steps per env
    train, runtime = cfg.train, cfg.runtime
    _check(train.episodes >= 1, "train.episodes", train.episodes, ">= 1")
    _check(train.checkpoint_every >= 1, "train.checkpoint_every", train.checkpoint_every, ">= 1")
    _check(train.max_frames >= 0, "train.max_frames", train.max_frames, ">= 0")
    _check(train.eval_every >= 0, "train.eval_every", train.eval_every, ">= 0")
    _check(train.eval_episodes >= 1, "train.eval_episodes", train.eval_episodes, ">= 1")
    _choice(train.eval_ranges, "train.eval_ranges", RANGE_SETS)
    _check(train.video >= 0, "train.video", train.video, ">= 0 (0: no animation)")
    _choice(runtime.kernel, "runtime.kernel", KERNELS)
    _choice(runtime.inference, "runtime.inference", INFERENCE_MODES)
    _check(runtime.threads >= 0, "runtime.threads", runtime.threads, ">= 0 (0: torch's default)")
    problem = device_problem(str(cfg.env.device))
    _check(problem is None, "env.device", str(cfg.env.device), problem or "")
    _choice(cfg.logger.name, "logger.name", LOGGERS)
    if cfg.logger.name == "wandb":
        from uav_snn_rl.training.logging import check_wandb_mode

        check_wandb_mode(str(cfg.logger.mode))  # before any work: online needs a key
    name = str(cfg.experiment_name)
    _check(
        bool(name) and "/" not in name and name not in (".", ".."),
        "experiment_name",
        name,
        "a non-empty name without '/' (it names the output folder)",
    )
    return spec


def _validate_task(cfg) -> EnvSpec:
    """The env enters here: :meth:`EnvSpec.from_config` checks the level, its body, its opening size and the
    training env's options (the rules between them live on the spec); then the rules that tie the env to the
    algorithm and the teacher."""
    try:
        spec = EnvSpec.from_config(cfg)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    task, privileged = spec.task, spec.privileged
    _check(
        not privileged or cfg.algorithm.mirror == "none",
        "model.critic_input",
        "privileged",
        "observation with algorithm.mirror (the privileged entry has no mirror map yet)",
    )
    _check(
        spec.body == DEFAULT_BODY or cfg.algorithm.mirror == "none",
        "algorithm.mirror",
        cfg.algorithm.mirror,
        f"none with body={cfg.body} (its attitude features have no mirror map yet)",
    )
    _validate_teacher(cfg, spec)
    if task.track is not None:
        scaled = cfg.curriculum.enabled and cfg.curriculum.start != cfg.env.window_size
        _check(not scaled, "curriculum.enabled", True, "false with task.track (a fixed track is not scaled)")
    return spec


def _validate_teacher(cfg, spec: EnvSpec) -> None:
    """``imitation.*`` needs a teacher: a level's planner, or the quadrotor's reference on any track."""
    for key in ("rounds", "anchor"):
        value = getattr(cfg.imitation, key)
        _check(value == 0 or spec.has_teacher, f"imitation.{key}", value, "0 with task=paper (no layout planner)")
    anchor = cfg.imitation.anchor
    _check(
        anchor == 0 or cfg.algorithm.mirror == "none",
        "imitation.anchor",
        anchor,
        "0 with algorithm.mirror (mirrored copies carry no teacher labels)",
    )
    _check(
        anchor == 0 or cfg.collector.kind == "vector",
        "imitation.anchor",
        anchor,
        "0 with collector.kind=episode (the vector collector's policy labels the states)",
    )


def _validate_imitation(imitation) -> None:
    for key in ("rounds", "critic_warmup"):
        _check(getattr(imitation, key) >= 0, f"imitation.{key}", getattr(imitation, key), ">= 0")
    for key in ("steps", "epochs", "minibatch_size", "keep"):
        _check(getattr(imitation, key) >= 1, f"imitation.{key}", getattr(imitation, key), ">= 1")
    _check(imitation.lr > 0, "imitation.lr", imitation.lr, "> 0")
    _check(imitation.anchor >= 0, "imitation.anchor", imitation.anchor, ">= 0")


def _validate_resume(resume) -> None:
    if resume is None or isinstance(resume, bool):
        return
    ok = isinstance(resume, str) and (resume.lower() in ("", *RESUME_WORDS) or Path(resume).is_file())
    _check(ok, "resume", resume, f"{', '.join(RESUME_WORDS)} or the path of a checkpoint file")


def body_names():
    from uav_snn_rl.envs.bodies import BODIES

    return BODIES


def _choice(value, key: str, allowed) -> None:
    _check(value in allowed, key, value, f"one of {', '.join(allowed)}")


def _validate_env(env, curriculum) -> None:
    from uav_snn_rl.envs import task_params

    try:  # the task validates its own parameters (one home for each rule)
        params = task_params(dict(env))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check(0 < curriculum.start <= params.box, "curriculum.start", curriculum.start, f"in (0, {params.box}]")
    _check(curriculum.warmup >= 0, "curriculum.warmup", curriculum.warmup, ">= 0")


def _validate_model(model) -> None:
    for key, allowed in (
        ("name", MODELS),
        ("backend", BACKENDS),
        ("head_reset", HEAD_RESETS),
        ("critic_input", CRITIC_INPUTS),
        ("memory", MEMORY),
    ):
        _choice(model[key], f"model.{key}", allowed)
    _check(model.num_steps >= 1, "model.num_steps", model.num_steps, ">= 1")
    _check(0 < model.beta <= 1, "model.beta", model.beta, "in (0, 1]")
    _check(model.threshold > 0, "model.threshold", model.threshold, "> 0")
    _check(
        len(model.hidden) >= 1 and all(h >= 1 for h in model.hidden),
        "model.hidden",
        list(model.hidden),
        "a non-empty list of positive sizes",
    )
    _check(0 < model.min_std <= model.max_std, "model.min_std", model.min_std, f"in (0, model.max_std={model.max_std}]")


def _validate_collector(collector) -> None:
    _choice(collector.kind, "collector.kind", COLLECTOR_KINDS)
    _check(collector.num_envs >= 1, "collector.num_envs", collector.num_envs, ">= 1")
    _check(
        collector.kind != "episode" or collector.num_envs == 1,
        "collector.num_envs",
        collector.num_envs,
        "1 with collector.kind=episode (one complete episode per update)",
    )
    _check(
        collector.kind != "vector" or collector.frames_per_batch >= collector.num_envs,
        "collector.frames_per_batch",
        collector.frames_per_batch,
        f">= collector.num_envs={collector.num_envs} with collector.kind=vector",
    )


def _validate_memory(cfg) -> None:
    """What training a stateful actor (``model.memory`` other than none) needs; nothing for a memoryless one
    (``algorithm.chunk_length`` is then ignored, as with ``collector.kind=episode``, whose episode is one chunk)."""
    if cfg.model.memory == "none":
        return
    algorithm, collector, length = cfg.algorithm, cfg.collector, cfg.algorithm.chunk_length
    key = "algorithm.chunk_length"
    _check(length >= 0, key, length, ">= 0 (0: a whole batch row)")
    if collector.kind == "episode":  # an episode is one chunk: chunk_length is not used
        _check(
            algorithm.minibatch_size == 0,
            "algorithm.minibatch_size",
            algorithm.minibatch_size,
            "0 with collector.kind=episode and model.memory (the episode is one sequence)",
        )
    else:
        steps = collector.frames_per_batch // collector.num_envs
        _check(
            length == 0 or steps % length == 0,
            key,
            length,
            f"0 or a divisor of the collector's {steps} steps per env (collector.frames_per_batch / num_envs)",
        )
        chunk = length or steps
        _check(
            algorithm.minibatch_size % chunk == 0,
            "algorithm.minibatch_size",
            algorithm.minibatch_size,
            f"a multiple of the chunk length {chunk} with model.memory={cfg.model.memory} (minibatches of chunks)",
        )
    _check(
        algorithm.batch_cut != "drop",
        "algorithm.batch_cut",
        algorithm.batch_cut,
        "bootstrap with model.memory (chunks cannot drop frames)",
    )
    _check(
        algorithm.mirror == "none",
        "algorithm.mirror",
        algorithm.mirror,
        "none with model.memory (a mirrored copy has no carried state)",
    )
    _check(cfg.model.name == "snn", "model.memory", cfg.model.memory, f"none with model.name={cfg.model.name}")


def _validate_algorithm(algorithm) -> None:
    _check(0 < algorithm.gamma <= 1, "algorithm.gamma", algorithm.gamma, "in (0, 1]")
    _check(algorithm.reward_scale > 0, "algorithm.reward_scale", algorithm.reward_scale, "> 0")
    _check(algorithm.actor_lr > 0, "algorithm.actor_lr", algorithm.actor_lr, "> 0")
    _check(algorithm.critic_lr > 0, "algorithm.critic_lr", algorithm.critic_lr, "> 0")
    _check(0 < algorithm.clip_epsilon < 1, "algorithm.clip_epsilon", algorithm.clip_epsilon, "in (0, 1)")
    _check(algorithm.epochs >= 1, "algorithm.epochs", algorithm.epochs, ">= 1")
    _check(algorithm.minibatch_size >= 0, "algorithm.minibatch_size", algorithm.minibatch_size, ">= 0 (0: whole batch)")
    _check(algorithm.target_kl >= 0, "algorithm.target_kl", algorithm.target_kl, ">= 0")
    _check(algorithm.kl_target > 0, "algorithm.kl_target", algorithm.kl_target, "> 0")
    _choice(algorithm.lr_schedule, "algorithm.lr_schedule", LR_SCHEDULES)
    _check(algorithm.entropy_coeff >= 0, "algorithm.entropy_coeff", algorithm.entropy_coeff, ">= 0")
    _check(
        algorithm.final_max_std >= 0,
        "algorithm.final_max_std",
        algorithm.final_max_std,
        ">= 0 (0: the cap stays model.max_std)",
    )
    _check(algorithm.critic_coeff >= 0, "algorithm.critic_coeff", algorithm.critic_coeff, ">= 0")
    _check(algorithm.max_grad_norm > 0, "algorithm.max_grad_norm", algorithm.max_grad_norm, "> 0")
    _choice(algorithm.advantage, "algorithm.advantage", ADVANTAGES)
    _check(0 <= algorithm.gae_lambda <= 1, "algorithm.gae_lambda", algorithm.gae_lambda, "in [0, 1]")
    _choice(algorithm.batch_cut, "algorithm.batch_cut", BATCH_CUTS)
    _choice(algorithm.advantage_stats, "algorithm.advantage_stats", ADVANTAGE_STATS)
    _check(0 <= algorithm.advantage_decay < 1, "algorithm.advantage_decay", algorithm.advantage_decay, "in [0, 1)")
    _choice(algorithm.mirror, "algorithm.mirror", MIRRORS)
