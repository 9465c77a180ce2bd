"""The training loop, the TorchRL way: collector -> returns -> ClipPPOLoss -> two optimisers.

Read it top to bottom: :func:`build` makes the pieces from a config, :class:`Trainer.run` is the loop.
"""

from __future__ import annotations

import math
import random
import signal
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from uav_snn_rl.envs import WindowCurriculum, make_env, task_params
from uav_snn_rl.envs.dynamics import EVENT_NAMES
from uav_snn_rl.models import make_agent
from uav_snn_rl.objectives import MonteCarloReturn
from uav_snn_rl.reporting.blocks import block_table
from uav_snn_rl.reporting.blocks import summary as block_summary
from uav_snn_rl.reporting.report import read_episodes, write_report
from uav_snn_rl import checkpoint as ckpt
from uav_snn_rl.training.collectors import EpisodeCollector, VectorCollector
from uav_snn_rl.training.logging import EpisodeLog, MetricsLogger
from uav_snn_rl.training.memory import tune_malloc

# how a run executes, not what it computes: a resumed run may change them
EXECUTION_OPTIONS = {"lean", "compile_dynamics", "compile", "kernel", "inference"}


def curriculum_of(cfg) -> WindowCurriculum:
    c = cfg.curriculum
    return WindowCurriculum(start=c.start, end=cfg.env.window_size, warmup=c.warmup, enabled=c.enabled)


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

    def forward(obs):
        if not torch.is_grad_enabled() and obs.shape[:-1] == (1,):
            return compiled(obs)
        return eager(obs)

    module.forward = forward


@dataclass
class Parts:
    env: object
    actor: object
    critic: object
    returns: object  # MonteCarloReturn or GAE
    loss: ClipPPOLoss
    opt_actor: torch.optim.Optimizer
    opt_critic: torch.optim.Optimizer
    curriculum: WindowCurriculum


def build(cfg) -> Parts:
    params = task_params(OmegaConf.to_container(cfg.env, resolve=True))
    curriculum = curriculum_of(cfg)
    env = make_env(num_envs=cfg.collector.num_envs, window_size=curriculum.size(0), seed=cfg.seed,
                   device=cfg.env.device, params=params)
    agent = make_agent(cfg.model, action_bound=params.action_bound)
    actor, critic = agent.actor, agent.critic
    maybe_compile(agent.actor_body, cfg.model.compile)
    maybe_compile(agent.critic_body, cfg.model.compile)
    a = cfg.algorithm
    if a.advantage == "gae":
        # TorchRL's GAE; vmap off because snnTorch-style surrogates do not support it
        returns = GAE(gamma=a.gamma, lmbda=a.gae_lambda, value_network=critic, average_gae=a.normalize_advantage,
                      deactivate_vmap=True)
    else:
        returns = MonteCarloReturn(gamma=a.gamma, value_network=critic, batch_cut=a.batch_cut,
                                   average_adv=a.normalize_advantage)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=a.clip_epsilon, entropy_bonus=a.entropy_coeff > 0,
                       entropy_coeff=a.entropy_coeff, critic_coeff=a.critic_coeff, loss_critic_type="l2",
                       normalize_advantage=False, functional=False)
    # fused: one kernel per step instead of ~10 ops per parameter tensor (the update's small batches are
    # overhead-bound); the same Adam
    fused = cfg.env.device == "cpu" or str(cfg.env.device).startswith("cuda")
    opt_actor = torch.optim.Adam(actor.parameters(), lr=a.actor_lr, fused=fused)
    opt_critic = torch.optim.Adam(critic.parameters(), lr=a.critic_lr, fused=fused)
    return Parts(env, actor, critic, returns, loss, opt_actor, opt_critic, curriculum)


def episode_rows(batch, start_episode: int, wall_time: float) -> list[dict]:
    """The finished episodes of a collected batch, as ``episodes.csv`` rows."""
    nxt = batch.get("next")
    done = nxt.get("done").squeeze(-1)
    if not bool(done.any()):
        return []
    ends = nxt[done]
    rows = []
    for i in range(ends.shape[0]):
        rows.append({
            "episode": start_episode + i + 1,
            "reward": round(float(ends["episode_reward"][i]), 4),
            "steps": int(ends["step_count"][i]),
            "windows_passed": int(ends["passed_windows"][i]),
            "success": int(bool(ends["success"][i])),
            "window_size": round(float(ends["window_size"][i, 0]), 4),
            "event": EVENT_NAMES[int(ends["event"][i])],
            "wall_time": round(wall_time, 3),
        })
    return rows


class Trainer:
    def __init__(self, cfg, run_dir: str | Path):
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "checkpoints").mkdir(exist_ok=True)
        if cfg.train.threads:
            torch.set_num_threads(cfg.train.threads)
        if cfg.train.tune_malloc:
            tune_malloc()
        seed_everything(cfg.seed)
        self.parts = build(cfg)
        self.episode = 0  # finished episodes
        self.frames = 0
        self.updates = 0
        self.elapsed = 0.0  # training wall time, summed over resumed segments
        self.run_id = None
        self.eval_history: list[dict] = []
        self._stop_signal = None
        self._resume_from = self._resume_path()
        if self._resume_from is not None:
            self._load(self._resume_from)

    # ------------------------------------------------------------------------------ checkpoints
    def _resume_path(self) -> Path | None:
        r = self.cfg.resume
        if r is False or r is None or (isinstance(r, str) and r.lower() in ("false", "")):
            return None
        if r is True or (isinstance(r, str) and r.lower() == "true"):
            path = self.run_dir / "checkpoints" / "last.pt"
            if not path.exists():
                raise ckpt.CheckpointError(f"resume=true but there is no checkpoint {str(path)!r} in this run dir")
            return path
        return Path(str(r))

    def state(self) -> dict:
        p = self.parts
        return {
            "actor": p.actor.state_dict(),
            "critic": p.critic.state_dict(),
            "opt_actor": p.opt_actor.state_dict(),
            "opt_critic": p.opt_critic.state_dict(),
            "episode": self.episode,
            "frames": self.frames,
            "updates": self.updates,
            "elapsed": self.elapsed,
            "env": p.env.base_env.get_task_state(),
            "rng": ckpt.rng_states(),
            "run_id": self.run_id,
            "config": OmegaConf.to_container(self.cfg, resolve=True),
            "model_config": OmegaConf.to_container(self.cfg.model, resolve=True),
            "env_config": OmegaConf.to_container(self.cfg.env, resolve=True),
        }

    def save(self, name: str = "last.pt") -> Path:
        path = self.run_dir / "checkpoints" / name
        ckpt.save_checkpoint(path, self.state())
        return path

    def _load(self, path: Path) -> None:
        data = ckpt.load_checkpoint(path)
        mine = OmegaConf.to_container(self.cfg, resolve=True)
        theirs = data.get("config", {})
        for section in ("model", "env", "algorithm", "collector", "curriculum"):
            diff = sorted(k for k in set(mine[section]) | set(theirs.get(section, {}))
                          if k not in EXECUTION_OPTIONS and mine[section].get(k) != theirs.get(section, {}).get(k))
            if diff:
                raise ckpt.CheckpointError(
                    f"checkpoint {str(path)!r} was made with another config: {section}.{diff[0]} is "
                    f"{theirs.get(section, {}).get(diff[0])!r} there, {mine[section].get(diff[0])!r} here")
        p = self.parts
        ckpt.load_state_checked(p.actor, data["actor"], "actor", path)
        ckpt.load_state_checked(p.critic, data["critic"], "critic", path)
        p.opt_actor.load_state_dict(data["opt_actor"])
        p.opt_critic.load_state_dict(data["opt_critic"])
        p.env.base_env.set_task_state(data["env"])
        ckpt.set_rng_states(data["rng"])
        self.episode, self.frames, self.updates = data["episode"], data["frames"], data["updates"]
        self.elapsed, self.run_id = data["elapsed"], data.get("run_id")

    def _on_signal(self, signum, frame):
        # first signal: finish the current update, checkpoint, stop; a second one stops at once
        if self._stop_signal is not None:
            raise KeyboardInterrupt(f"second signal {signum}: stopping without a final checkpoint")
        self._stop_signal = signum

    def make_collector(self):
        c, p = self.cfg.collector, self.parts
        if c.kind == "episode":
            return EpisodeCollector(p.env, p.actor, p.curriculum.size, start_episode=self.episode,
                                    total_episodes=self.cfg.train.episodes, lean=c.lean,
                                    compile_dynamics=c.compile_dynamics)
        return VectorCollector(p.env, p.actor, c.frames_per_batch, p.curriculum.size, start_episode=self.episode)

    def evaluate_now(self) -> dict:
        """Deterministic evaluation on the task proper (window = env.window_size), as ``uav-snn-eval``."""
        from uav_snn_rl.evaluation.evaluate import evaluate

        t = self.cfg.train
        # the evaluation env draws from torch's global RNG, which also samples the training actions:
        # restore it afterwards, so how often a run evaluates does not change what it learns
        with torch.random.fork_rng(devices=[]):
            return evaluate("learned", self.parts.env.base_env.params, episodes=t.eval_episodes,
                            window_size=self.cfg.env.window_size, seed=10_000 + self.updates,
                            actor=self.parts.actor, trajectories=0)

    def progress(self) -> float:
        """Fraction of the run's budget used: frames when ``train.max_frames`` is set, else episodes."""
        t = self.cfg.train
        return self.frames / t.max_frames if t.max_frames > 0 else self.episode / t.episodes

    def final_evaluation(self) -> dict:
        """``uav-snn-eval checkpoint=RUN/checkpoints/final.pt`` into ``RUN/eval.json`` (deterministic policy,
        ``train.eval_episodes`` episodes, PD and random baselines beside it)."""
        from uav_snn_rl.evaluation.cli import EvalConfig, run_eval

        ev = OmegaConf.structured(EvalConfig(checkpoint=str(self.run_dir / "checkpoints" / "final.pt"),
                                             episodes=self.cfg.train.eval_episodes,
                                             window_size=self.cfg.env.window_size))
        return run_eval(ev, str(self.run_dir))

    # ------------------------------------------------------------------------------------ update
    def update(self, batch) -> dict:
        p, a = self.parts, self.cfg.algorithm
        if a.reward_scale != 1.0:  # returns, advantages and the critic's targets in scaled units
            batch.set(("next", "reward"), batch.get(("next", "reward")) * a.reward_scale)
        p.returns(batch)
        flat = batch.reshape(-1)
        if "mc_valid" in flat.keys():
            flat = flat[flat.get("mc_valid")]
        n = flat.shape[0]
        if n < a.min_update_steps:  # e.g. batch_cut=drop left nothing complete
            return {}
        mb = a.minibatch_size if 0 < a.minibatch_size < n else n
        if a.lr_schedule == "linear":
            left = max(0.0, 1.0 - self.progress())
            for opt, lr in ((p.opt_actor, a.actor_lr), (p.opt_critic, a.critic_lr)):
                for group in opt.param_groups:
                    group["lr"] = lr * left
        stats = []
        per_epoch = len(range(0, n - mb + 1, mb))  # minibatches per epoch
        epochs_run = 0
        for _ in range(a.epochs):
            if a.target_kl > 0 and stats:
                # k3 = mean(r - 1 - log r) >= 0 (CleanRL's approx_kl) of the last epoch, from the loss's mean
                # ratio and k1 = -mean(log r); above the target, that epoch moved the policy too far: stop
                if float(torch.stack([x[9] for x in stats[-per_epoch:]]).mean()) > a.target_kl:
                    break
            epochs_run += 1
            order = torch.randperm(n) if mb < n else torch.arange(n)
            for start in range(0, n - mb + 1, mb):
                out = p.loss(flat[order[start:start + mb]])
                total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
                if a.lr_schedule == "adaptive":
                    self._steer_lr(float(out["mean_ratio"] - 1 + out["kl_approx"]))
                p.opt_actor.zero_grad(set_to_none=True)
                p.opt_critic.zero_grad(set_to_none=True)
                total.backward()
                gn_a = torch.nn.utils.clip_grad_norm_(p.actor.parameters(), a.max_grad_norm)
                gn_c = torch.nn.utils.clip_grad_norm_(p.critic.parameters(), a.max_grad_norm)
                p.opt_actor.step()
                p.opt_critic.step()
                stats.append(torch.stack([out["loss_objective"].detach(), out["loss_critic"].detach(),
                                          out.get("loss_entropy", torch.zeros(())).detach(),
                                          out["kl_approx"].detach(), out["clip_fraction"].detach(),
                                          out["explained_variance"].detach().reshape(()),
                                          out["entropy"].detach() if "entropy" in out.keys() else torch.zeros(()),
                                          gn_a.detach(), gn_c.detach(),
                                          (out["mean_ratio"] - 1 + out["kl_approx"]).detach()]))
        s = torch.stack(stats).mean(0).tolist()
        self.updates += 1
        # the policy's exploration noise over the batch (std of the raw action, as sampled)
        action_std = float(flat.get("scale").mean()) if "scale" in flat.keys() else float("nan")
        return {"train/lr_actor": p.opt_actor.param_groups[0]["lr"], "train/epochs": epochs_run,
                "train/action_std": action_std,
                "loss/objective": s[0], "loss/critic": s[1], "loss/entropy": s[2], "train/approx_kl": s[3],
                "train/clipfrac": s[4], "train/explained_variance": s[5], "train/entropy": s[6],
                "train/grad_norm_actor": s[7], "train/grad_norm_critic": s[8], "train/approx_kl_k3": s[9]}

    def _steer_lr(self, kl: float) -> None:
        """rl_games' adaptive schedule: this minibatch's k3 KL (policy before this step vs the one that
        collected the batch) above 2x ``kl_target`` divides both lrs by 1.5 (down to 1% of the set lr); below
        half of it multiplies them by 1.5 (up to the set lr). The lr lives in the optimisers, so it resumes."""
        p, a = self.parts, self.cfg.algorithm
        scale = p.opt_actor.param_groups[0]["lr"] / a.actor_lr
        if kl > 2 * a.kl_target:
            scale = max(scale / 1.5, 0.01)
        elif kl < a.kl_target / 2:
            scale = min(scale * 1.5, 1.0)
        for opt, lr in ((p.opt_actor, a.actor_lr), (p.opt_critic, a.critic_lr)):
            for group in opt.param_groups:
                group["lr"] = lr * scale

    # ---------------------------------------------------------------------------------------- loop
    def run(self) -> dict:
        cfg, p = self.cfg, self.parts
        total = cfg.train.episodes
        logger = MetricsLogger(cfg.logger.name, self.run_dir, OmegaConf.to_container(cfg, resolve=True),
                               project=cfg.logger.project, mode=cfg.logger.mode, group=cfg.logger.group,
                               run_id=self.run_id)
        self.run_id = logger.run_id
        log = EpisodeLog(self.run_dir / "episodes.csv", keep_first=self.episode if self._resume_from else None)
        collector = self.make_collector()
        old_handlers = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        recent = deque(maxlen=100)
        bar = None
        if cfg.train.progress:
            from tqdm import tqdm

            by_frames = cfg.train.max_frames > 0  # the fast preset's budget is frames
            bar = tqdm(total=cfg.train.max_frames if by_frames else total,
                       initial=self.frames if by_frames else self.episode, desc="train",
                       unit="frame" if by_frames else "ep", dynamic_ncols=True)
        t_segment = time.perf_counter() - self.elapsed
        try:
            max_frames = cfg.train.max_frames
            while self.episode < total and (max_frames == 0 or self.frames < max_frames):
                episodes_before = self.episode
                t0 = time.perf_counter()
                batch = collector.collect_one()
                t_collect = time.perf_counter() - t0
                steps = batch.numel()
                self.frames += steps
                rows = episode_rows(batch, self.episode, time.perf_counter() - t_segment)
                metrics = {}
                t1 = time.perf_counter()
                if steps >= cfg.algorithm.min_update_steps:
                    metrics.update(self.update(batch))
                t_update = time.perf_counter() - t1
                for row in rows:
                    log.write(row)
                    recent.append(row["success"])
                self.episode += len(rows)
                self.elapsed = time.perf_counter() - t_segment
                if rows:
                    last = rows[-1]
                    metrics.update({"train/reward": last["reward"], "train/episode_length": last["steps"],
                                    "train/windows_passed": last["windows_passed"],
                                    "train/success_rate": sum(recent) / len(recent),
                                    "train/window_size": last["window_size"], "train/frames": self.frames,
                                    "time/collect": t_collect, "time/update": t_update,
                                    "time/elapsed": self.elapsed})
                if metrics:  # every update's losses, even one in which no episode ended
                    logger.log(metrics, step=self.episode)
                if bar is not None:
                    bar.update(steps if cfg.train.max_frames > 0 else len(rows))
                    if rows:
                        bar.set_postfix(success=f"{sum(recent) / len(recent):.0%}", reward=f"{rows[-1]['reward']:.0f}",
                                        w=f"{rows[-1]['window_size']:.1f}")
                if cfg.train.eval_every and self.updates % cfg.train.eval_every == 0:
                    t_eval = time.perf_counter()
                    ev = self.evaluate_now()
                    self.eval_history.append({"updates": self.updates, "frames": self.frames,
                                              "train_time_s": round(self.elapsed, 3),
                                              "success_rate": ev["success_rate"],
                                              "mean_steps_success": ev["mean_steps_success"]})
                    logger.log({"eval/success_rate": ev["success_rate"], "eval/mean_reward": ev["mean_reward"],
                                "eval/train_time_s": self.elapsed, "eval/frames": self.frames}, step=self.episode)
                    with open(self.run_dir / "eval_history.csv", "a") as f:
                        if f.tell() == 0:
                            f.write("updates,frames,train_time_s,success_rate,mean_steps_success\n")
                        h = self.eval_history[-1]
                        f.write(f"{h['updates']},{h['frames']},{h['train_time_s']},{h['success_rate']},"
                                f"{h['mean_steps_success']}\n")
                    # evaluation time is not training time
                    t_segment += time.perf_counter() - t_eval
                crossed = self.episode // cfg.train.checkpoint_every > episodes_before // cfg.train.checkpoint_every
                if crossed or self._stop_signal is not None:
                    self.save()
                if self._stop_signal is not None:
                    break
        finally:
            if bar is not None:
                bar.close()
            for s, h in old_handlers.items():
                signal.signal(s, h)
            log.close()
            if hasattr(collector, "shutdown"):
                collector.shutdown()
        interrupted = self._stop_signal is not None
        self.save()
        if not interrupted:
            self.save("final.pt")
        rows = read_episodes(self.run_dir / "episodes.csv")
        summary = block_summary(rows)
        summary["blocks"] = [b for b in block_table(rows) if b["n"]]
        summary.update({"wall_time_s": round(self.elapsed, 2), "frames": self.frames, "interrupted": interrupted})
        if cfg.train.final_eval and not interrupted:
            summary["eval_success_rate"] = self.final_evaluation()["success_rate"]
        logger.summary(summary)
        logger.close()
        if cfg.train.report and not interrupted:
            try:
                summary["report"] = str(write_report(self.run_dir))
            except Exception as exc:  # a report problem must not lose a finished run
                print(f"warning: the report could not be written: {exc}")
        if interrupted:
            raise KeyboardInterrupt(f"stopped by signal {self._stop_signal}; resume with resume=true")
        return summary
