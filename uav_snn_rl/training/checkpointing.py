"""What a run keeps in its checkpoints and how it resumes from one, exactly: the part of :class:`Trainer` that
is about the run's state rather than its loop (the trainer inherits it)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from uav_snn_rl import checkpoint as ckpt
from uav_snn_rl.envs.spec import DEFAULT_BODY
from uav_snn_rl.runfiles import EVAL_HISTORY_CSV, LAST_CHECKPOINT, METRICS_CSV
from uav_snn_rl.training.config import Config

# the config sections a resumed run must share with its checkpoint (runtime, train, logger may change); the
# body (a top-level key) is checked beside them
SCIENCE_SECTIONS = ("model", "env", "task", "algorithm", "collector", "curriculum", "imitation")
# run files appended row by row; episodes.csv is rewritten from its first rows instead (EpisodeLog)
APPENDED_FILES = (EVAL_HISTORY_CSV, METRICS_CSV)


class Checkpointing:
    """Checkpoint and resume for a :class:`~uav_snn_rl.training.trainer.Trainer` (its ``cfg``, ``run_dir``,
    ``parts``, counters and ``collector``)."""

    def _resume_path(self) -> Path | None:
        resume = self.cfg.resume
        if resume is False or resume is None or (isinstance(resume, str) and resume.lower() in ("false", "")):
            return None
        if resume is True or (isinstance(resume, str) and resume.lower() == "true"):
            path = self.run_dir / LAST_CHECKPOINT
            if not path.exists():
                raise ckpt.CheckpointError(f"resume=true but there is no checkpoint {str(path)!r} in this run dir")
            return path
        return Path(str(resume))

    def state(self) -> dict:
        parts = self.parts
        return {
            "actor": parts.actor.state_dict(),
            "critic": parts.critic.state_dict(),
            "opt_actor": parts.opt_actor.state_dict(),
            "opt_critic": parts.opt_critic.state_dict(),
            "advantage_norm": parts.returns.norm.state_dict() if hasattr(parts.returns, "norm") else None,
            "episode": self.episode,
            "frames": self.frames,
            "updates": self.updates,
            "elapsed": self.elapsed,
            "env": parts.env.base_env.get_task_state(),
            "rng": ckpt.rng_states(),
            "collector": self._collector_state,
            # the appended run files as they were: a resumed run cuts them back to these sizes (whole rows)
            "files": {
                name: (self.run_dir / name).stat().st_size for name in APPENDED_FILES if (self.run_dir / name).exists()
            },
            "run_id": self.run_id,
            "config": OmegaConf.to_container(self.cfg, resolve=True),
            "model_config": OmegaConf.to_container(self.cfg.model, resolve=True),
            "env_config": OmegaConf.to_container(self.cfg.env, resolve=True),
            "task_config": OmegaConf.to_container(self.cfg.task, resolve=True),
        }

    @property
    def _collector_state(self) -> dict | None:
        if self._collector_closed is not None:
            return self._collector_closed
        return self.collector.state() if hasattr(self.collector, "state") else None

    def save(self, name: str = LAST_CHECKPOINT) -> Path:
        path = self.run_dir / name
        ckpt.save_checkpoint(path, self.state())
        return path

    def _check_same_science(self, theirs: dict, path: Path) -> None:
        mine = OmegaConf.to_container(self.cfg, resolve=True)
        defaults = OmegaConf.to_container(OmegaConf.structured(Config), resolve=True)
        for section in SCIENCE_SECTIONS:
            # a setting added after the checkpoint was made counts as its default there
            here = _leaves(mine[section])
            there = _leaves(_with_defaults(defaults.get(section, {}), theirs.get(section, {})))
            diff = [k for k in {**here, **there} if here.get(k) != there.get(k)]  # the schema's order: name first
            if diff:
                raise ckpt.CheckpointError(
                    f"checkpoint {str(path)!r} was made with another config: {section}.{diff[0]} is "
                    f"{there.get(diff[0])!r} there, {here.get(diff[0])!r} here"
                )

    def _load(self, path: Path) -> None:
        data = ckpt.load_checkpoint(path)
        self._check_same_science(data.get("config", {}), path)
        there = dict(data.get("config", {})).get("body", DEFAULT_BODY)  # older checkpoints: the point mass
        if there != self.cfg.body:
            here = self.cfg.body
            raise ckpt.CheckpointError(
                f"checkpoint {str(path)!r} was made with another config: body is {there!r} there, {here!r} here"
            )
        parts = self.parts
        ckpt.load_state_checked(parts.actor, data["actor"], "actor", path)
        ckpt.load_state_checked(parts.critic, data["critic"], "critic", path)
        parts.opt_actor.load_state_dict(data["opt_actor"])
        parts.opt_critic.load_state_dict(data["opt_critic"])
        if hasattr(parts.returns, "norm"):  # the running advantage moments (same science: the checkpoint has them)
            parts.returns.norm.load_state_dict(data["advantage_norm"])
        parts.env.base_env.set_task_state(data["env"])
        ckpt.set_rng_states(data["rng"])
        self.episode, self.frames, self.updates = data["episode"], data["frames"], data["updates"]
        self.elapsed, self.run_id = data["elapsed"], data.get("run_id")
        self._restore = {k: data.get(k) for k in ("env", "rng", "collector", "files")}

    def _cut_run_files(self) -> None:
        """A resumed run's appended files, cut back to their sizes at the checkpoint: no row written after
        it survives, and neither does a row a kill cut in half. A run that starts afresh in a directory that
        holds an earlier attempt's files (killed before its first checkpoint) starts them empty."""
        if self._restore is None:
            for name in APPENDED_FILES:
                (self.run_dir / name).unlink(missing_ok=True)
            return
        for name, size in (self._restore.get("files") or {}).items():
            path = self.run_dir / name
            if path.exists() and path.stat().st_size > size:
                with open(path, "r+b") as f:
                    f.truncate(size)

    def _restore_collector(self, collector) -> None:
        """Continue the checkpoint's in-flight episodes: building TorchRL's collector reset the env (and may
        have drawn random numbers), so the env and the RNGs are restored again, then the collector's carrier."""
        saved = self._restore
        if saved is None or saved.get("collector") is None or not hasattr(collector, "load_state"):
            return
        self.parts.env.base_env.set_task_state(saved["env"])
        ckpt.set_rng_states(saved["rng"])
        collector.load_state(saved["collector"])


def _with_defaults(defaults: dict, saved: dict) -> dict:
    """``saved`` with every setting it lacks (at any depth, e.g. ``task.train.*``) taken from ``defaults``."""
    out = dict(defaults)
    for key, value in saved.items():
        both_dicts = isinstance(value, dict) and isinstance(defaults.get(key), dict)
        out[key] = _with_defaults(defaults[key], value) if both_dicts else value
    return out


def _leaves(section: dict, prefix: str = "") -> dict:
    """A config section as ``{dotted key: value}``, so a difference names its setting (``train.width``)."""
    out = {}
    for key, value in section.items():
        if isinstance(value, dict):
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
