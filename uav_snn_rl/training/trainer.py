"""The training loop, the TorchRL way: collector -> returns -> ClipPPOLoss -> two optimisers.

Read it top to bottom: :func:`build` makes the pieces from a config, :class:`Trainer.run` is the loop, one
:meth:`Trainer.iteration` per collected batch; the PPO update itself is :mod:`uav_snn_rl.training.ppo`.
"""

from __future__ import annotations

import random
import signal
import time
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from uav_snn_rl.envs import EnvSpec, WindowCurriculum
from uav_snn_rl.envs.dynamics import EVENT_NAMES
from uav_snn_rl.envs.observations import CRITIC_OBSERVATION, privileged_count
from uav_snn_rl.models import Agent, make_agent, memory_transforms
from uav_snn_rl.objectives import MonteCarloReturn, NormalizedReturns, RunningAdvantageNorm
from uav_snn_rl.reporting.blocks import block_table
from uav_snn_rl.reporting.blocks import summary as block_summary
from uav_snn_rl.reporting.report import write_report
from uav_snn_rl.reporting.stats import ROLLING_WINDOW
from uav_snn_rl.runfiles import (
    CHECKPOINTS_DIR,
    EPISODES_CSV,
    EVAL_HISTORY_CSV,
    FINAL_CHECKPOINT,
    FLIGHTS_GIF,
    read_episodes,
)
from uav_snn_rl.runtime import apply_runtime
from uav_snn_rl.training.checkpointing import Checkpointing
from uav_snn_rl.training.collectors import EpisodeCollector, VectorCollector
from uav_snn_rl.training.logging import EpisodeLog, EvalHistory, MetricsLogger
from uav_snn_rl.training.ppo import PPOUpdate, is_stateful
from uav_snn_rl.training.progress import TrainProgress
from uav_snn_rl.training.symmetry import mirrors_of

# periodic evaluations draw their start states from this seed + the update count: never a training seed
PERIODIC_EVAL_SEED = 10_000


def curriculum_of(cfg) -> WindowCurriculum:
    curriculum = cfg.curriculum
    return WindowCurriculum(
        start=curriculum.start, end=cfg.env.window_size, warmup=curriculum.warmup, enabled=curriculum.enabled
    )


def critic_input(spec: EnvSpec) -> dict:
    """What the critic reads: the actor's observation, or with ``model.critic_input=privileged`` (the spec's
    ``privileged``) that followed by the level's privileged entry (an asymmetric actor-critic)."""
    if not spec.privileged:
        return {}
    width = spec.observation_width + privileged_count(spec.task)
    return {"critic_obs_key": CRITIC_OBSERVATION, "critic_in_features": width}


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def maybe_compile(module: torch.nn.Module, enabled: bool) -> None:
    """Compile a network body's per-decision inference (batch 1, no gradient) in place.

    That is the paper protocol's hot path: one decision per env step, where per-op overhead dominates. The
    shapes there are static, so it compiles once (tens of seconds, cached on disk afterwards). Updates run
    over batches of varying length; compiling them with dynamic shapes cost minutes here for little gain,
    so they stay eager (and exact: the no-gradient path never touches the surrogate).
    """
    if not enabled:
        return
    eager = module.forward
    compiled = torch.compile(eager, dynamic=False)

    def forward(obs, return_trains: bool = False):
        if not return_trains and not torch.is_grad_enabled() and obs.shape[:-1] == (1,):
            return compiled(obs)
        return eager(obs, return_trains=True) if return_trains else eager(obs)

    module.forward = forward


@dataclass
class Parts:
    env: object
    agent: Agent
    returns: object  # MonteCarloReturn or GAE, or either in NormalizedReturns (running moments)
    loss: ClipPPOLoss
    opt_actor: torch.optim.Optimizer
    opt_critic: torch.optim.Optimizer
    curriculum: WindowCurriculum
    spec: EnvSpec  # the env they were built for

    @property
    def actor(self):
        return self.agent.actor

    @property
    def critic(self):
        return self.agent.critic


def make_returns(algorithm, critic):
    """The advantage module of ``algorithm.advantage`` (our Monte Carlo return, the paper, or TorchRL's GAE),
    normalising over the batch or, with ``advantage_stats=running``, followed by running moments."""
    per_batch = algorithm.normalize_advantage and algorithm.advantage_stats == "batch"
    if algorithm.advantage == "gae":
        # vmap off because snnTorch-style surrogates do not support it
        estimator = GAE(
            gamma=algorithm.gamma,
            lmbda=algorithm.gae_lambda,
            value_network=critic,
            average_gae=per_batch,
            deactivate_vmap=True,
        )
    else:
        estimator = MonteCarloReturn(
            gamma=algorithm.gamma, value_network=critic, batch_cut=algorithm.batch_cut, average_adv=per_batch
        )
    if algorithm.normalize_advantage and algorithm.advantage_stats == "running":
        return NormalizedReturns(estimator, RunningAdvantageNorm(algorithm.advantage_decay))
    return estimator


def build(cfg, spec: EnvSpec | None = None) -> Parts:
    """The run's parts from its config; ``spec``: the config's :class:`EnvSpec` when already built."""
    spec = EnvSpec.from_config(cfg) if spec is None else spec
    curriculum = curriculum_of(cfg)
    env = spec.make_env(cfg.collector.num_envs, seed=cfg.seed, device=cfg.env.device, window_size=curriculum.size(0))
    runtime = cfg.runtime
    agent = make_agent(
        cfg.model,
        action_bound=spec.action_bound,
        action_dim=spec.action_dim,
        in_features=spec.observation_width,  # what the actor reads (and a privileged critic before its entry)
        **critic_input(spec),
        kernel=runtime.kernel,
        inference=runtime.inference,
    )
    # one device switch (env.device): the networks live where the env does; off the CPU the bodies run torch
    # ops (the native kernels take CPU tensors), and check_devices fails loudly on anything left behind
    agent.actor.to(cfg.env.device)
    agent.critic.to(cfg.env.device)
    if is_stateful(agent.actor):  # model.memory: the env tracks episode starts and carries the actor's state
        env.append_transform(memory_transforms(agent.actor))
    maybe_compile(agent.actor_body, runtime.compile)
    maybe_compile(agent.critic_body, runtime.compile)
    algorithm = cfg.algorithm
    loss = ClipPPOLoss(
        agent.actor,
        agent.critic,
        clip_epsilon=algorithm.clip_epsilon,
        entropy_bonus=algorithm.entropy_coeff > 0,
        entropy_coeff=algorithm.entropy_coeff,
        critic_coeff=algorithm.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=False,
        functional=False,
    )
    # fused: one kernel per step instead of ~10 ops per parameter tensor (the update's small batches are
    # overhead-bound); the same Adam
    fused = cfg.env.device == "cpu" or str(cfg.env.device).startswith("cuda")
    opt_actor = torch.optim.Adam(agent.actor.parameters(), lr=algorithm.actor_lr, fused=fused)
    opt_critic = torch.optim.Adam(agent.critic.parameters(), lr=algorithm.critic_lr, fused=fused)
    returns = make_returns(algorithm, agent.critic)
    if isinstance(returns, NormalizedReturns):
        returns.norm.to(cfg.env.device)  # its moments live beside the advantages
    parts = Parts(env, agent, returns, loss, opt_actor, opt_critic, curriculum, spec)
    check_devices(parts, cfg.env.device)
    return parts


def _on(t: torch.Tensor, want: torch.device) -> bool:
    return t.device.type == want.type and (want.index is None or t.device.index == want.index)


def check_devices(parts: Parts, device) -> None:
    """The env (its specs and state tensors) and every parameter and buffer of the actor, the critic, the
    loss and the advantage normalisation on ``device``, else one error naming what is elsewhere: nothing
    silently stays on the CPU."""
    want = torch.device(device)
    base = parts.env.base_env if hasattr(parts.env, "base_env") else parts.env
    named = [("env", torch.empty(0, device=parts.env.device))]
    named += [(f"env.{k}", v) for k, v in vars(base).items() if isinstance(v, torch.Tensor)]
    state = getattr(base, "_state", None)
    named += [(f"env.state.{k}", getattr(state, k)) for k in getattr(state, "_fields", ())]  # a TaskState
    modules = [("actor", parts.actor), ("critic", parts.critic), ("loss", parts.loss)]
    if isinstance(getattr(parts.env, "transform", None), torch.nn.Module):
        modules.append(("env.transform", parts.env.transform))  # e.g. FeatureNorm's scale
    if isinstance(getattr(parts.returns, "norm", None), torch.nn.Module):
        modules.append(("returns.norm", parts.returns.norm))  # the running advantage moments
    for owner, module in modules:
        named += [(f"{owner}.{k}", v) for k, v in (*module.named_parameters(), *module.named_buffers())]
    stray = [f"{name} ({t.device})" for name, t in named if isinstance(t, torch.Tensor) and not _on(t, want)]
    if stray:
        more = f" and {len(stray) - 4} more" if len(stray) > 4 else ""
        raise RuntimeError(f"env.device={device} but {', '.join(stray[:4])}{more} live elsewhere")


def episode_rows(batch, start_episode: int, wall_time: float) -> list[dict]:
    """The finished episodes of a collected batch, as ``episodes.csv`` rows."""
    nxt = batch.get("next")
    done = nxt.get("done").squeeze(-1)
    if not bool(done.any()):
        return []
    ends = nxt[done]
    rows = []
    for i in range(ends.shape[0]):
        rows.append(
            {
                "episode": start_episode + i + 1,
                "reward": round(float(ends["episode_reward"][i]), 4),
                "steps": int(ends["step_count"][i]),
                "windows_passed": int(ends["passed_windows"][i]),
                "success": int(bool(ends["success"][i])),
                "window_size": round(float(ends["window_size"][i, 0]), 4),
                "event": EVENT_NAMES[int(ends["event"][i])],
                "wall_time": round(wall_time, 3),
            }
        )
    return rows


@dataclass
class _Session:
    """What one call of :meth:`Trainer.run` writes to and reads from."""

    logger: MetricsLogger
    episodes: EpisodeLog
    evals: EvalHistory
    collector: object
    display: TrainProgress
    recent: deque  # success of the last ROLLING_WINDOW episodes


class Trainer(Checkpointing):
    """The run: build the parts, loop collect -> update -> log -> evaluate -> checkpoint, then finish."""

    def __init__(self, cfg, run_dir: str | Path, spec: EnvSpec | None = None):
        """``spec``: the config's :class:`EnvSpec` when already built (``validate``'s), else built here."""
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / CHECKPOINTS_DIR).mkdir(exist_ok=True)
        apply_runtime(cfg.runtime.threads, cfg.runtime.tune_malloc)
        seed_everything(cfg.seed)
        self.parts = build(cfg, spec)
        self.spec = self.parts.spec
        mirrors = mirrors_of(self.spec.task, cfg.algorithm.mirror)
        self.ppo = PPOUpdate(self.parts, cfg.algorithm, mirrors, anchor=cfg.imitation.anchor)
        if self.ppo.chunk_length is not None and cfg.collector.kind == "episode":
            self.ppo.chunk_length = 0  # a stateful actor's episode is one chunk (algorithm.chunk_length not used)
        self.episode = 0  # finished episodes
        self.frames = 0
        self.updates = 0
        self.elapsed = 0.0  # training wall time, summed over resumed segments
        self.run_id = None
        self.final_results: dict | None = None  # the final evaluation (eval.json), once run
        self._t_segment = 0.0  # perf_counter at which this segment's training time started
        self.collector = None  # made by run(); its carried state goes into every checkpoint
        self._collector_closed: dict | None = None  # that state, kept when the collector shuts down
        self._restore: dict | None = None  # what a resumed run restores once its collector exists
        self._stop_signal = None
        self._resume_from = self._resume_path()
        if self._resume_from is not None:
            self._load(self._resume_from)

    def _on_signal(self, signum, frame):
        # first signal: finish the current update, checkpoint, stop; a second one stops at once
        if self._stop_signal is not None:
            raise KeyboardInterrupt(f"second signal {signum}: stopping without a final checkpoint")
        self._stop_signal = signum

    # ------------------------------------------------------------------------------------ pieces
    def make_collector(self):
        parts, runtime = self.parts, self.cfg.runtime
        if self.cfg.collector.kind == "episode":
            return EpisodeCollector(
                parts.env,
                parts.actor,
                parts.curriculum.size,
                start_episode=self.episode,
                total_episodes=self.cfg.train.episodes,
                lean=runtime.lean,
                compile_dynamics=runtime.compile_dynamics,
            )
        frames_per_batch = self.cfg.collector.frames_per_batch
        policy = parts.actor
        if self.cfg.imitation.anchor > 0:  # the teacher labels each state as it is flown (it reads the env's now)
            from uav_snn_rl.training.imitation import teacher_of, with_teacher_labels

            policy = with_teacher_labels(parts.actor, teacher_of(parts.env.base_env))
        return VectorCollector(parts.env, policy, frames_per_batch, parts.curriculum.size, start_episode=self.episode)

    def evaluate_now(self) -> dict:
        """Deterministic evaluation on the task proper (window = env.window_size), as ``uav-snn-eval``."""
        from uav_snn_rl.evaluation.evaluate import evaluate

        train = self.cfg.train
        # the evaluation env draws from torch's global RNG, which also samples the training actions:
        # restore it afterwards, so how often a run evaluates does not change what it learns
        with torch.random.fork_rng(devices=[]):
            return evaluate(
                "learned",
                self.spec.evaluation(train.eval_ranges),
                episodes=train.eval_episodes,
                seed=PERIODIC_EVAL_SEED + self.updates,
                actor=self.parts.actor,
                trajectories=0,
            )

    def progress(self) -> float:
        """Fraction of the run's budget used: frames when ``train.max_frames`` is set, else episodes."""
        train = self.cfg.train
        return self.frames / train.max_frames if train.max_frames > 0 else self.episode / train.episodes

    def final_evaluation(self) -> dict:
        """``uav-snn-eval checkpoint=RUN/checkpoints/final.pt`` into ``RUN/eval.json`` (deterministic policy,
        ``train.eval_episodes`` episodes, PD and random baselines beside it)."""
        from uav_snn_rl.evaluation.evaluate import KEPT_TRAJECTORIES
        from uav_snn_rl.evaluation.run import evaluate_run

        train = self.cfg.train
        self.final_results = evaluate_run(
            self.run_dir,
            checkpoint=str(self.run_dir / FINAL_CHECKPOINT),
            spec=self.spec.evaluation(train.eval_ranges),  # the checkpoint's own env, as uav-snn-eval flies it
            episodes=train.eval_episodes,
            trajectories=max(KEPT_TRAJECTORIES, train.video),
            device=self.cfg.env.device,
        )
        if train.video:
            from uav_snn_rl.envs.render import write_flights_animation

            self.final_results["videos"] = [
                str(p)
                for p in write_flights_animation(
                    self.final_results["trajectories"][: train.video], self.spec, self.run_dir / FLIGHTS_GIF
                )
            ]
        return self.final_results

    def update(self, batch) -> dict:
        """One PPO update on ``batch``; its statistics by name ({} when the batch was too short). The first
        ``imitation.critic_warmup`` updates after imitation train the critic alone."""
        im = self.cfg.imitation
        self.ppo.train_actor = not (im.rounds > 0 and self.updates < im.critic_warmup)
        stats = self.ppo(batch, self.progress())
        if stats:
            self.updates += 1
        return stats

    def _budget_spent(self) -> bool:
        train = self.cfg.train
        return self.episode >= train.episodes or (train.max_frames > 0 and self.frames >= train.max_frames)

    # ---------------------------------------------------------------------------------------- loop
    def run(self) -> dict:
        old_handlers = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        s = self._open_session()
        self._t_segment = time.perf_counter() - self.elapsed
        try:
            while not self._budget_spent():
                self.iteration(s)
                if self._stop_signal is not None:
                    break
        finally:
            s.display.close()
            for sig, handler in old_handlers.items():
                signal.signal(sig, handler)
            s.episodes.close()
            if hasattr(s.collector, "shutdown"):
                self._collector_closed = self._collector_state  # the last checkpoints still need it
                s.collector.shutdown()
        return self._finish(s.logger)

    def _open_session(self) -> _Session:
        cfg = self.cfg
        self._cut_run_files()
        logger = MetricsLogger(
            cfg.logger.name,
            self.run_dir,
            OmegaConf.to_container(cfg, resolve=True),
            project=cfg.logger.project,
            mode=cfg.logger.mode,
            group=cfg.logger.group,
            run_id=self.run_id,
        )
        self.run_id = logger.run_id
        evals = EvalHistory(self.run_dir / EVAL_HISTORY_CSV)
        if self.cfg.imitation.rounds > 0 and self._resume_from is None:  # before the collector resets the env
            self.imitate(logger, evals)
        episodes = EpisodeLog(self.run_dir / EPISODES_CSV, keep_first=self.episode if self._resume_from else None)
        by_frames = cfg.train.max_frames > 0  # the fast preset's budget is frames
        display = TrainProgress(
            cfg.train.progress,
            cfg.train.max_frames if by_frames else cfg.train.episodes,
            self.frames if by_frames else self.episode,
            "frame" if by_frames else "episode",
        )
        self.collector = self.make_collector()
        self._restore_collector(self.collector)
        recent = deque((int(r["success"]) for r in episodes.kept), maxlen=ROLLING_WINDOW)  # a resumed run's too
        return _Session(logger, episodes, evals, self.collector, display, recent)

    def imitate(self, logger: MetricsLogger, evals: EvalHistory) -> None:
        """DAgger from the layout planner (``imitation.*``, training/imitation.py): its frames count in the
        budget and its seconds in the training time; a checkpoint after it, so a resumed run never repeats it."""
        from uav_snn_rl.training.imitation import PlannerImitation

        im = self.cfg.imitation
        dagger = PlannerImitation(
            self.parts,
            im.rounds,
            im.steps,
            im.epochs,
            im.minibatch_size,
            im.lr,
            im.keep,
            self.cfg.algorithm.chunk_length,
        )
        display = TrainProgress(self.cfg.train.progress, im.rounds, 0, "round", label="imitation")

        def report(r: int, stats: dict) -> None:
            logger.log({**stats, "imitation/round": r}, step=0)
            display.update(1)

        t0 = time.perf_counter()
        try:
            out = dagger.run(report)
        finally:
            display.close()
        self.frames += out["frames"]
        self.elapsed += time.perf_counter() - t0
        self._t_segment = time.perf_counter() - self.elapsed
        if self.cfg.train.eval_every:
            self._record_evaluation(logger, evals)  # the imitated policy, before any PPO update
        self.save()

    def iteration(self, s: _Session) -> None:
        """Collect one batch, update on it, log its episodes; evaluate and checkpoint when due."""
        episodes_before = self.episode
        self.ppo.schedule_exploration(self.progress())
        t0 = time.perf_counter()
        batch = s.collector.collect_one()
        t_collect = time.perf_counter() - t0
        steps = batch.numel()
        self.frames += steps
        rows = episode_rows(batch, self.episode, time.perf_counter() - self._t_segment)
        t1 = time.perf_counter()
        metrics = self.update(batch) if steps >= self.cfg.algorithm.min_update_steps else {}
        t_update = time.perf_counter() - t1
        for row in rows:
            s.episodes.write(row)
            s.recent.append(row["success"])
        self.episode += len(rows)
        self.elapsed = time.perf_counter() - self._t_segment
        if rows:
            metrics.update(self._episode_metrics(rows[-1], s.recent, t_collect, t_update))
        if metrics:  # every update's losses, even one in which no episode ended
            s.logger.log(metrics, step=self.episode)
        last = rows[-1] if rows else None
        s.display.update(
            steps if self.cfg.train.max_frames > 0 else len(rows),
            *((sum(s.recent) / len(s.recent), last["reward"], last["window_size"]) if last else ()),
        )
        every = self.cfg.train.eval_every
        if every and self.updates % every == 0:
            self._periodic_evaluation(s)
        crossed = self.episode // self.cfg.train.checkpoint_every > episodes_before // self.cfg.train.checkpoint_every
        if crossed or self._stop_signal is not None:
            self.save()

    def _episode_metrics(self, last: dict, recent: deque, t_collect: float, t_update: float) -> dict:
        return {
            "train/reward": last["reward"],
            "train/episode_length": last["steps"],
            "train/windows_passed": last["windows_passed"],
            "train/success_rate": sum(recent) / len(recent),
            "train/window_size": last["window_size"],
            "train/frames": self.frames,
            "time/collect": t_collect,
            "time/update": t_update,
            "time/elapsed": self.elapsed,
        }

    def _periodic_evaluation(self, s: _Session) -> None:
        self._record_evaluation(s.logger, s.evals)

    def _record_evaluation(self, logger: MetricsLogger, evals: EvalHistory) -> None:
        t_eval = time.perf_counter()
        ev = self.evaluate_now()
        evals.append(
            {
                "updates": self.updates,
                "frames": self.frames,
                "train_time_s": round(self.elapsed, 3),
                "success_rate": ev["success_rate"],
                "mean_steps_success": ev["mean_steps_success"],
            }
        )
        logger.log(
            {
                "eval/success_rate": ev["success_rate"],
                "eval/mean_reward": ev["mean_reward"],
                "eval/train_time_s": self.elapsed,
                "eval/frames": self.frames,
            },
            step=self.episode,
        )
        self._t_segment += time.perf_counter() - t_eval  # evaluation time is not training time

    def _finish(self, logger: MetricsLogger) -> dict:
        """Checkpoints, the summary, the final evaluation and the report; re-raises an interruption."""
        interrupted = self._stop_signal is not None
        self.save()
        if not interrupted:
            self.save(FINAL_CHECKPOINT)
        rows = read_episodes(self.run_dir)
        summary = block_summary(rows)
        summary["blocks"] = [b for b in block_table(rows) if b["n"]]
        summary.update({"wall_time_s": round(self.elapsed, 2), "frames": self.frames, "interrupted": interrupted})
        summary["updates"] = self.updates  # PPO updates; the imitation before them, as it ran (rounds x steps x envs)
        im = self.cfg.imitation
        if im.rounds > 0:
            summary["imitation"] = {"rounds": im.rounds, "frames": im.rounds * im.steps * self.cfg.collector.num_envs}
        if self.cfg.train.final_eval and not interrupted:
            summary["eval_success_rate"] = self.final_evaluation()["success_rate"]
        logger.summary(summary)
        logger.close()
        if self.cfg.train.report and not interrupted:
            try:
                summary["report"] = str(write_report(self.run_dir, self.cfg.collector.kind))
            except Exception as exc:  # a report problem must not lose a finished run
                warnings.warn(f"the report could not be written: {exc}", stacklevel=1)
        if interrupted:
            raise KeyboardInterrupt(f"stopped by signal {self._stop_signal}; resume with resume=true")
        return summary
