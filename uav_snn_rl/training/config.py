"""Typed config schema (registered in Hydra's ConfigStore) and start-up validation.

A misspelt key or a value of the wrong type is rejected by OmegaConf's struct mode; values with a domain
(window size, dt, gamma, ...) are checked by :func:`validate`, which names the key, the value and the range.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class EnvConfig:
    window_size: float = 20.0  # final opening size w = h (the task proper; the curriculum ends here)
    dt: float = 0.5  # integration step
    v_max: float = 3.0  # per-axis speed limit
    action_bound: float = 0.7  # per-axis acceleration limit; also the tanh action scale
    max_steps: int = 220  # timeout (truncation) after this many steps
    box: float = 100.0  # the box is [0, box]^3
    entry_x: float = 60.0  # plane of the first window
    corridor_length: float = 10.0  # spacing of the window planes
    step_penalty: float = 0.1  # base penalty per step
    window_rewards: List[float] = field(default_factory=lambda: [40.0, 80.0, 150.0])  # per window passed
    success_reward: float = 200.0  # extra after the third window
    out_of_bounds_penalty: float = 50.0
    missed_window_penalty: float = 50.0
    timeout_penalty: float = 10.0
    centering_coeff: float = 0.003  # env term: -c * (|y-50| + |z-50|)
    lateral_coeff: float = 0.02  # env term: -c * (|vy| + |vz|)
    progress_coeff: float = 0.25  # shaping: c * (distance to target plane gained), clipped
    progress_clip: float = 0.4
    align_max: float = 0.3  # shaping: clip(max - c * normalised offset, -max, max)
    align_coeff: float = 0.1
    stability_coeff: float = 0.02  # shaping: -c * (|vy| + |vz|) (a second time, as the reference run)
    corridor_bonus: float = 0.1  # shaping: paid near the target plane inside the opening
    device: str = "cpu"  # torch device of the env


@dataclass
class CurriculumConfig:
    enabled: bool = True  # False: every episode uses env.window_size
    start: float = 60.0  # opening size of the first episode
    warmup: int = 800  # episodes over which the size shrinks linearly to env.window_size


@dataclass
class ModelConfig:
    name: str = "snn"  # snn | ann
    num_steps: int = 20  # T, internal SNN steps per decision
    beta: float = 0.9  # LIF leak
    threshold: float = 1.0  # LIF threshold (subtract reset)
    surrogate_slope: float = 25.0  # fast-sigmoid surrogate slope
    hidden: List[int] = field(default_factory=lambda: [256, 64])  # hidden layer sizes
    init_std: float = 0.08  # weights ~ N(0, init_std)
    init_bias: float = 0.05  # biases = init_bias
    head_reset: str = "subtract"  # output heads' LIF: subtract (paper: they fire and reset) | none (leaky integrator)
    squash_mean: bool = True  # mean = bound * tanh(m) as the paper (then squashed again by the env transform)
    min_std: float = 0.03  # std = softplus(m) + min_std, clamped to [min_std, max_std]
    max_std: float = 1.0
    backend: str = "fused"  # fused (layer-by-layer LIF) | snntorch (step-by-step snntorch.Leaky)
    kernel: str = "auto"  # fused LIF loop: native (C, one call per layer) | torch | auto (native if it builds)
    inference: str = "event"  # no-grad forward: event (native, row by row) | dense (layer by layer); the same bits
    compile: bool = False  # torch.compile the network bodies (large speed-up after a one-time compile)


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
    lr_schedule: str = "constant"  # constant | linear (to 0 over the budget, CleanRL) | adaptive (rl_games: KL-steered)
    kl_target: float = 0.01  # adaptive: lrs /1.5 when a minibatch's k3 KL > 2x this, x1.5 (up to the set lr) when < 1/2
    entropy_coeff: float = 0.0005  # entropy bonus
    critic_coeff: float = 0.5  # value-loss weight (squared error)
    max_grad_norm: float = 1.0  # grad-norm clip, per network
    advantage: str = "mc"  # mc (Monte Carlo return) | gae
    gae_lambda: float = 0.95  # only for advantage=gae
    batch_cut: str = "bootstrap"  # where a batch cuts an episode: bootstrap (from the critic) | drop
    normalize_advantage: bool = True  # over the batch (= the episode in the paper protocol)
    min_update_steps: int = 2  # batches shorter than this skip the update (the paper)


@dataclass
class CollectorConfig:
    kind: str = "episode"  # episode: one complete episode per update (paper) | vector: torchrl Collector
    num_envs: int = 1  # environments in the batched env
    frames_per_batch: int = 0  # vector collector only: frames per update (num_envs * steps)
    lean: bool = True  # episode collector: plain tensor loop, bit-equal to env.rollout (false: env.rollout)
    compile_dynamics: bool = True  # episode collector: torch.compile the env step for the lean loop


@dataclass
class TrainConfig:
    episodes: int = 3000  # stop after this many finished episodes
    max_frames: int = 0  # also stop after this many env frames (0: no frame limit)
    checkpoint_every: int = 100  # episodes between checkpoints (checkpoints/last.pt)
    eval_every: int = 0  # vector collector: updates between deterministic evaluations (0: none)
    eval_episodes: int = 1000  # episodes per periodic evaluation (and per final evaluation)
    final_eval: bool = True  # evaluate final.pt deterministically at the end into RUN/eval.json (as uav-snn-eval)
    threads: int = 0  # torch threads (0: leave torch's default)
    tune_malloc: bool = True  # keep large blocks in glibc's heap (big-batch SNN passes ~30% faster; Linux only)
    progress: bool = True  # show a progress bar
    report: bool = True  # write the report when training ends


@dataclass
class LoggerConfig:
    name: str = "wandb"  # wandb (offline files) | csv | none
    project: str = "uav-snn-rl"  # W&B project name
    mode: str = "offline"  # W&B mode; offline never touches the network
    group: Optional[str] = None  # W&B group (sweeps set it)


@dataclass
class Config:
    seed: int = 7  # seeds torch, numpy, python and the env
    resume: Any = False  # false | true (continue this run dir) | PATH to a checkpoint
    experiment_name: str = "paper"  # set by the experiment group (paper | fast)
    env: EnvConfig = field(default_factory=EnvConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def register_configs() -> None:
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)


class ConfigError(ValueError):
    """A user error in the configuration: reported as one line, no traceback."""


def _check(ok: bool, key: str, value, rule: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is invalid: must be {rule}")


def validate(cfg) -> None:
    """Every value with a domain, checked before any work."""
    e, m, a, c, t = cfg.env, cfg.model, cfg.algorithm, cfg.collector, cfg.train
    _check(e.box > 0, "env.box", e.box, "> 0")
    _check(0 < e.window_size <= e.box, "env.window_size", e.window_size, f"in (0, {e.box}] (the box)")
    _check(e.dt > 0, "env.dt", e.dt, "> 0")
    _check(e.v_max > 0, "env.v_max", e.v_max, "> 0")
    _check(e.action_bound > 0, "env.action_bound", e.action_bound, "> 0")
    _check(e.max_steps >= 1, "env.max_steps", e.max_steps, ">= 1")
    _check(len(e.window_rewards) == 3, "env.window_rewards", list(e.window_rewards), "a list of 3 numbers")
    cur = cfg.curriculum
    _check(0 < cur.start <= e.box, "curriculum.start", cur.start, f"in (0, {e.box}]")
    _check(cur.warmup >= 0, "curriculum.warmup", cur.warmup, ">= 0")
    _check(m.name in ("snn", "ann"), "model.name", m.name, "one of snn, ann")
    _check(m.num_steps >= 1, "model.num_steps", m.num_steps, ">= 1")
    _check(0 < m.beta <= 1, "model.beta", m.beta, "in (0, 1]")
    _check(m.threshold > 0, "model.threshold", m.threshold, "> 0")
    _check(m.backend in ("fused", "snntorch"), "model.backend", m.backend, "one of fused, snntorch")
    _check(m.kernel in ("auto", "native", "torch"), "model.kernel", m.kernel, "one of auto, native, torch")
    _check(m.inference in ("dense", "event"), "model.inference", m.inference, "one of event, dense")
    _check(m.head_reset in ("subtract", "none"), "model.head_reset", m.head_reset, "one of subtract, none")
    _check(cfg.algorithm.target_kl >= 0, "algorithm.target_kl", cfg.algorithm.target_kl, ">= 0")
    _check(cfg.algorithm.reward_scale > 0, "algorithm.reward_scale", cfg.algorithm.reward_scale, "> 0")
    _check(cfg.algorithm.kl_target > 0, "algorithm.kl_target", cfg.algorithm.kl_target, "> 0")
    _check(cfg.algorithm.lr_schedule in ("constant", "linear", "adaptive"), "algorithm.lr_schedule",
           cfg.algorithm.lr_schedule, "one of constant, linear, adaptive")
    _check(len(m.hidden) >= 1 and all(h >= 1 for h in m.hidden), "model.hidden", list(m.hidden),
           "a non-empty list of positive sizes")
    _check(0 < m.min_std <= m.max_std, "model.min_std", m.min_std, f"in (0, model.max_std={m.max_std}]")
    _check(0 < a.gamma <= 1, "algorithm.gamma", a.gamma, "in (0, 1]")
    _check(a.actor_lr > 0, "algorithm.actor_lr", a.actor_lr, "> 0")
    _check(a.critic_lr > 0, "algorithm.critic_lr", a.critic_lr, "> 0")
    _check(0 < a.clip_epsilon < 1, "algorithm.clip_epsilon", a.clip_epsilon, "in (0, 1)")
    _check(a.epochs >= 1, "algorithm.epochs", a.epochs, ">= 1")
    _check(a.minibatch_size >= 0, "algorithm.minibatch_size", a.minibatch_size, ">= 0 (0: whole batch)")
    _check(a.entropy_coeff >= 0, "algorithm.entropy_coeff", a.entropy_coeff, ">= 0")
    _check(a.critic_coeff >= 0, "algorithm.critic_coeff", a.critic_coeff, ">= 0")
    _check(a.max_grad_norm > 0, "algorithm.max_grad_norm", a.max_grad_norm, "> 0")
    _check(a.advantage in ("mc", "gae"), "algorithm.advantage", a.advantage, "one of mc, gae")
    _check(0 <= a.gae_lambda <= 1, "algorithm.gae_lambda", a.gae_lambda, "in [0, 1]")
    _check(a.batch_cut in ("bootstrap", "drop"), "algorithm.batch_cut", a.batch_cut, "one of bootstrap, drop")
    _check(c.kind in ("episode", "vector"), "collector.kind", c.kind, "one of episode, vector")
    _check(c.num_envs >= 1, "collector.num_envs", c.num_envs, ">= 1")
    _check(c.kind != "episode" or c.num_envs == 1, "collector.num_envs", c.num_envs,
           "1 with collector.kind=episode (one complete episode per update)")
    _check(c.kind != "vector" or c.frames_per_batch >= c.num_envs, "collector.frames_per_batch",
           c.frames_per_batch, f">= collector.num_envs={c.num_envs} with collector.kind=vector")
    _check(t.episodes >= 1, "train.episodes", t.episodes, ">= 1")
    _check(t.checkpoint_every >= 1, "train.checkpoint_every", t.checkpoint_every, ">= 1")
    _check(t.max_frames >= 0, "train.max_frames", t.max_frames, ">= 0")
    _check(cfg.logger.name in ("wandb", "csv", "none"), "logger.name", cfg.logger.name, "one of wandb, csv, none")
    _check(cfg.experiment_name in ("paper", "fast"), "experiment", cfg.experiment_name, "one of paper, fast")
