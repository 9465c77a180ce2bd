"""``uav-snn-train`` / ``python -m uav_snn_rl.cli.train``: Hydra entry point of the trainer.

Examples::

    uav-snn-train                                   # the paper protocol (3000 episodes, seed 7)
    uav-snn-train experiment=fast                   # the fast preset (what `make train` runs)
    uav-snn-train seed=3 train.episodes=50 logger=csv hydra.run.dir=runs/try
    uav-snn-train hydra.run.dir=runs/try resume=true   # continue a killed run
    uav-snn-train hydra.run.dir=runs/try resume=auto   # skip it if finished, else resume or start it
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from uav_snn_rl.cli.helptext import register as register_help
from uav_snn_rl.runfiles import EVAL_HISTORY_CSV, EVAL_JSON, FINAL_CHECKPOINT, LAST_CHECKPOINT, read_eval_history
from uav_snn_rl.training.config import Config, ConfigError, validate  # importing it registers the schema

register_help("train", Config)  # --help: conf/config.yaml's hydra.help.template


def run(cfg: DictConfig, run_dir: str) -> dict:
    from uav_snn_rl.cli.evaluate import print_table
    from uav_snn_rl.training.trainer import Trainer

    spec = validate(cfg)  # the env the config defines: built (and checked) once
    auto = resolve_auto_resume(cfg, run_dir)
    if auto == "skip":
        print(f"skipped (finished): {run_dir}")
        return {"skipped": True}
    if auto == "resume":
        print(f"resuming from {LAST_CHECKPOINT}: {run_dir}")
    with Preemption():
        trainer = Trainer(cfg, run_dir, spec)
        summary = trainer.run()
    if trainer.final_results is not None:
        print_table(trainer.final_results)
    print_summary(summary, run_dir, cfg.collector.kind, cfg.train.max_frames)
    return summary


def resolve_auto_resume(cfg: DictConfig, run_dir: str) -> str | None:
    """``resume=auto`` (every conf/sweep sets it, so a sweep run again picks up where it stopped): ``"skip"``
    when the run in ``run_dir`` has finished (its final checkpoint, and ``eval.json`` when ``train.final_eval``);
    else ``"resume"`` with ``resume`` set to true when ``checkpoints/last.pt`` exists, ``"start"`` with it set
    to false when not. None (and nothing changed) for any other ``resume``."""
    if not (isinstance(cfg.resume, str) and cfg.resume.lower() == "auto"):
        return None
    run_path = Path(run_dir)
    if (run_path / FINAL_CHECKPOINT).is_file() and (not cfg.train.final_eval or (run_path / EVAL_JSON).is_file()):
        return "skip"
    cfg.resume = (run_path / LAST_CHECKPOINT).is_file()
    return "resume" if cfg.resume else "start"


class Preemption:
    """SIGUSR2, which submitit has SLURM send ``signal_delay_s`` before a time limit (and on preemption), as
    checkpoint-then-requeue.

    submitit's own USR2 handler requeues the job and exits on the spot, losing the run since its last periodic
    checkpoint. Inside this block a USR2 that arrives while the trainer is training becomes the SIGTERM the
    trainer handles (finish the update, write ``checkpoints/last.pt``, stop); submitit's handler (the launcher's
    ``checkpoint()``, then the requeue) runs once the trainer has stopped, and the requeued job resumes it
    through ``resume=auto``. Without submitit, USR2 stops a run as SIGTERM does. A USR2 outside training (while
    building, during the final evaluation) goes straight to the handler that was there before.
    """

    def __enter__(self) -> Preemption:
        self.caught = None
        self.sigterm_before = signal.getsignal(signal.SIGTERM)
        self.before = signal.signal(signal.SIGUSR2, self._on_usr2)
        return self

    def _on_usr2(self, signum, frame) -> None:
        if signal.getsignal(signal.SIGTERM) != self.sigterm_before:  # the trainer's handler: it is training
            self.caught = (signum, frame)
            signal.raise_signal(signal.SIGTERM)
        else:
            signal.signal(signal.SIGUSR2, self.before)
            if callable(self.before):
                self.before(signum, frame)
            elif self.before == signal.SIG_DFL:
                signal.raise_signal(signum)

    def __exit__(self, *exc) -> bool:
        signal.signal(signal.SIGUSR2, self.before)
        if self.caught is not None and callable(self.before):  # submitit: checkpoint() and requeue (it exits)
            self.before(*self.caught)
        return False


class OutputDirCheck(Callback):
    """Hydra callback (conf/config.yaml): a run or sweep directory that cannot be made or written is one line
    naming it, exit status 2, before Hydra's own traceback."""

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        _exit_if_unwritable(str(config.hydra.run.dir), "run")

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        _exit_if_unwritable(str(config.hydra.sweep.dir), "sweep")


def _exit_if_unwritable(path: str, what: str) -> None:
    try:
        Path(path).mkdir(parents=True, exist_ok=True)  # what Hydra does next, with the reason kept
        reason = None if os.access(path, os.W_OK | os.X_OK) else os.strerror(errno.EACCES)
    except OSError as exc:
        reason = exc.strerror or str(exc)
    if reason:
        print(f"error: cannot write {what} directory {path}: {reason}", file=sys.stderr)
        sys.exit(2)


def print_summary(s: dict, run_dir: str, collector: str = "episode", max_frames: int = 0) -> None:
    print(f"\nTraining summary ({run_dir})")
    print(f"  episodes            : {s['episodes']}")
    if "updates" in s:  # what learning happened: PPO updates, and the imitation rounds before them
        im = s.get("imitation")
        before = f", after {im['rounds']} imitation rounds ({im['frames']:,} frames)" if im else ""
        print(f"  updates             : {s['updates']} PPO updates{before}")
    if "frames" in s:  # a frame budget ends with the batch (or imitation round) that reaches it: said, not hidden
        over = max_frames > 0 and s["frames"] > max_frames
        note = f"  (train.max_frames={max_frames:,}: a run stops with the batch that reaches it)" if over else ""
        print(f"  frames              : {s['frames']:,}{note}")
    if s.get("episodes"):
        print(f"  full successes      : {s['successes']}  ({100 * s['success_rate']:.2f}%)")
        print(f"  mean reward         : {s['mean_reward']:.2f}")
        print(f"  mean windows passed : {s['mean_windows_passed']:.2f}")
        print(f"  mean episode length : {s['mean_steps']:.2f} steps")
    print(f"  wall time           : {s['wall_time_s']:.1f} s")
    if collector == "vector":  # many envs per update: the paper's episode blocks would mislead
        _print_evaluations(Path(run_dir))
    else:
        for b in s.get("blocks", []):
            print(
                f"  episodes {b['first']:>4}-{b['last']:<4} (n={b['n']:>4}): success {b['success_pct']:5.1f}%  "
                f"reward {b['mean_reward']:7.2f}  windows {b['mean_windows']:.2f}  steps {b['mean_steps']:.2f}"
            )
    if "eval_success_rate" in s:
        print(f"  final policy        : {100 * s['eval_success_rate']:.1f}% deterministic success (eval.json)")
    print(f"  checkpoint          : {Path(run_dir) / FINAL_CHECKPOINT}")
    if s.get("report"):
        print(f"  report              : {s['report']}")


def _print_evaluations(run_dir: Path) -> None:
    """A batched run's periodic evaluations: the first at 90, 95 and 99%, and the last, in updates and frames."""
    from uav_snn_rl.reporting.targets import TARGET_MARKS, first_hits

    if not (run_dir / EVAL_HISTORY_CSV).is_file():
        print("  periodic evaluations: none (train.eval_every=0)")
        return
    hits = first_hits(read_eval_history(run_dir))
    for name, row in [*((f"first {m:.0%}", hits[m]) for m in TARGET_MARKS), ("last", hits["last"])]:
        text = (
            "not reached"
            if row is None
            else (
                f"{100 * row['success_rate']:.1f}% at update {row['updates']}, {row['frames']:,} frames, "
                f"{row['train_time_s']:.0f} s"
            )
        )
        print(f"  {name + ' evaluation':<20}: {text}")


@hydra.main(version_base="1.3", config_path="pkg://uav_snn_rl.conf", config_name="config")
def _main(cfg: DictConfig) -> None:
    from uav_snn_rl.checkpoint import CheckpointError
    from uav_snn_rl.cli.runlog import RunLog

    run_dir = HydraConfig.get().runtime.output_dir
    with RunLog(run_dir):  # train.log holds what the run prints
        try:
            run(cfg, run_dir)
        except (ConfigError, CheckpointError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)
        except OSError as exc:
            if exc.filename is None:
                raise
            print(f"error: {exc.filename}: {exc.strerror}", file=sys.stderr)
            sys.exit(2)
        except KeyboardInterrupt as exc:
            print(f"interrupted: {exc}", file=sys.stderr)
            sys.exit(130)


def missing_launcher(argv: list[str]) -> str | None:
    """One line naming the extra to install when a sweep asks for the SLURM launcher and it is absent."""
    import importlib.util

    wants_slurm = any(a.replace(" ", "") in ("hydra/launcher=slurm", "hydra/launcher=submitit_slurm") for a in argv)
    if wants_slurm and importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None:
        return 'error: hydra/launcher=slurm needs the submitit launcher: pip install "uav-snn-rl[slurm]"'
    return None


def main() -> None:
    message = missing_launcher(sys.argv[1:])
    if message:
        print(message, file=sys.stderr)
        sys.exit(2)
    _main()


if __name__ == "__main__":
    main()
