"""A run directory: the names of its files, and one reader for each of them.

What training, evaluation and the reports write and read, named once, with the readers every layer above
uses (the trainer reads its own episodes back, the reports and tables read them all). A building block: it
reaches only ``envs`` and ``checkpoint`` (lazily, for the run's task), so the trainer's writers and the
reports' readers agree on the files without the reports importing the trainer.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from uav_snn_rl.envs import EnvSpec

# ``episodes.csv``: one row per finished training episode, in this column order.
EPISODE_COLUMNS = ("episode", "reward", "steps", "windows_passed", "success", "window_size", "event", "wall_time")
OPTIONAL_EPISODE_COLUMNS = ("wall_time",)  # absent from older runs; the reports do not need it
REQUIRED_EPISODE_COLUMNS = tuple(c for c in EPISODE_COLUMNS if c not in OPTIONAL_EPISODE_COLUMNS)
# the type of each numeric column as the reports read it ("event" is text)
EPISODE_TYPES = {
    "episode": int,
    "reward": float,
    "steps": int,
    "windows_passed": int,
    "success": int,
    "window_size": float,
}
# ``eval_history.csv``: one row per periodic evaluation, in this column order, with these types
EVAL_HISTORY_TYPES = {"updates": int, "frames": int, "train_time_s": float, "success_rate": float}
EVAL_HISTORY_COLUMNS = (*EVAL_HISTORY_TYPES, "mean_steps_success")  # the last is "None" without a success

EPISODES_CSV = "episodes.csv"
EVAL_JSON = "eval.json"  # the final evaluation (``train.final_eval`` or ``uav-snn-eval``)
EVAL_HISTORY_CSV = "eval_history.csv"  # the periodic evaluations during training
SUMMARY_JSON = "summary.json"
METRICS_CSV = "metrics.csv"  # logger=csv: step,key,value
CHECKPOINTS_DIR = "checkpoints"
LAST_CHECKPOINT = "checkpoints/last.pt"  # every train.checkpoint_every episodes and on a signal; resume reads it
FINAL_CHECKPOINT = "checkpoints/final.pt"
HYDRA_CONFIG = ".hydra/config.yaml"
HYDRA_OVERRIDES = ".hydra/overrides.yaml"
EVAL_TRAIN_JSON = "eval_train.json"  # task table: the final policy on the level's training ranges (a cache)
TRAIN_RANGES_DIR = "train_ranges"  # ... and the evaluation run that wrote it
FLIGHTS_GIF = "flights.gif"  # an animation of evaluation flights, when one was rendered
REPORT_MD = "report.md"
FIGURES_DIR = "figures"


def write_json(path: str | Path, values, indent: int = 1) -> None:
    """``path`` holds ``values`` as JSON, or what it held before: written to a temporary file beside it, then
    renamed over it (a run killed mid-write never leaves a truncated eval.json that a resumed sweep would take
    for a finished run's)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(values, indent=indent))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_episodes(run_dir: str | Path) -> list[dict]:
    """``episodes.csv`` rows with numeric types, sorted by episode."""
    path = Path(run_dir) / EPISODES_CSV
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in REQUIRED_EPISODE_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = []
        for r in reader:
            try:
                rows.append({**{c: convert(r[c]) for c, convert in EPISODE_TYPES.items()}, "event": r["event"]})
            except (TypeError, ValueError) as exc:  # a short row gives None, a bad field a ValueError
                raise ValueError(f"{path}, line {reader.line_num}: {exc}") from None
    return sorted(rows, key=lambda r: r["episode"])


def read_eval_history(run_dir: str | Path) -> list[dict]:
    """``eval_history.csv`` rows with numeric types (``mean_steps_success`` None without a success); a
    ValueError naming the file when the run has none or it holds no evaluation."""
    path = Path(run_dir) / EVAL_HISTORY_CSV
    if not path.is_file():
        raise ValueError(f"{path} not found: train with train.eval_every=N (> 0) to evaluate periodically")
    with open(path, newline="", encoding="utf-8") as f:
        try:
            rows = [_eval_history_row(r) for r in csv.DictReader(f)]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: unreadable row ({exc})") from None
    if not rows:
        raise ValueError(f"{path} holds no evaluation")
    return rows


def _eval_history_row(r: Mapping[str, str]) -> dict:
    steps = r.get("mean_steps_success")
    row = {c: convert(r[c]) for c, convert in EVAL_HISTORY_TYPES.items()}
    return {**row, "mean_steps_success": None if steps in (None, "", "None") else float(steps)}


def read_metrics(run_dir: str | Path) -> list[tuple[int, str, float]]:
    """``metrics.csv`` (logger=csv) as (step, key, value) triples in the order they were logged."""
    with open(Path(run_dir) / METRICS_CSV, newline="", encoding="utf-8") as f:
        return [(int(r["step"]), r["key"], float(r["value"])) for r in csv.DictReader(f)]


def read_eval(run_dir: str | Path, required: tuple[str, ...] = ("success_rate",)) -> dict:
    """``eval.json``; a ValueError naming the file when it is not a JSON object holding ``required``."""
    return read_json(Path(run_dir) / EVAL_JSON, required)


def read_json(path: str | Path, required: tuple[str, ...] = ()) -> dict:
    """A run's JSON file (eval.json, summary.json, an evaluation cache) as an object holding ``required``."""
    try:
        result = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(result, dict) or any(k not in result for k in required):
        expected = f" with at least {', '.join(repr(k) for k in required)}" if required else ""
        raise ValueError(f"{path}: expected a JSON object{expected}")
    return result


def read_summary(run_dir: str | Path) -> dict:
    """``summary.json``: the figures of the whole run (episodes, successes, wall time, frames, ...)."""
    return read_json(Path(run_dir) / SUMMARY_JSON)


def read_overrides(run_dir: str | Path) -> list[str]:
    """The Hydra overrides of the run (``.hydra/overrides.yaml``); a ValueError when they are not a list."""
    import yaml

    try:
        overrides = yaml.safe_load((Path(run_dir) / HYDRA_OVERRIDES).read_text(encoding="utf-8")) or []
    except yaml.YAMLError as exc:
        raise ValueError(str(exc)) from None
    if not isinstance(overrides, list):
        raise ValueError("not a list of overrides")
    return [str(o) for o in overrides]


def read_config_section(run_dir: str | Path, section: str) -> dict | None:
    """A resolved section of the run's ``.hydra/config.yaml`` (None without one, or when it is unreadable:
    an evaluation's config has no ``env`` or ``collector``)."""
    path = Path(run_dir) / HYDRA_CONFIG
    if not path.is_file():
        return None
    import yaml
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        cfg = OmegaConf.load(path)
        node = cfg.get(section) if OmegaConf.is_dict(cfg) else None
        return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_dict(node) else None
    except (OSError, yaml.YAMLError, OmegaConfBaseException):  # unreadable: the caller's next source
        return None


def read_config_value(run_dir: str | Path, key: str):
    """A top-level value of the run's ``.hydra/config.yaml`` (``seed``), None without one."""
    import yaml

    path = Path(run_dir) / HYDRA_CONFIG
    if not path.is_file():
        return None
    try:
        return (yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get(key)
    except yaml.YAMLError:
        return None


def run_collector_kind(run_dir: str | Path) -> str:
    """How the run collected: ``episode`` (one complete episode per update, the paper protocol) or ``vector``
    (batches from many envs); ``episode`` when its config does not say (older runs, a bare episodes.csv)."""
    collector = read_config_section(run_dir, "collector") or {}
    return str(collector.get("kind", "episode"))


def run_env_spec(run_dir: str | Path, result: Mapping | None = None) -> EnvSpec:
    """The env a run flew (an :class:`~uav_snn_rl.envs.spec.EnvSpec`), for its figures: from the ``env``, ``task``
    and ``body`` of its ``.hydra/config.yaml``, else from its checkpoint (``eval.json``'s, else
    ``checkpoints/final.pt``), else the env's defaults."""
    from uav_snn_rl.envs import EnvSpec

    run_dir = Path(run_dir)
    env = read_config_section(run_dir, "env")
    if env is not None:
        config = {"body": read_config_value(run_dir, "body")}
        return EnvSpec.from_records(env, read_config_section(run_dir, "task"), config)
    checkpoints = [Path(result["checkpoint"])] if result and result.get("checkpoint") else []
    for path in (*checkpoints, run_dir / FINAL_CHECKPOINT):
        data = _checkpoint_records(path)
        if data is not None:
            return EnvSpec.from_checkpoint(data)
    return EnvSpec()


def _checkpoint_records(path: Path) -> dict | None:
    """A checkpoint's records if it is readable and has an env config, else None (the caller's next source)."""
    if not path.is_file():
        return None
    from uav_snn_rl.checkpoint import CheckpointError, load_checkpoint

    try:
        data = load_checkpoint(path)
    except CheckpointError:
        return None
    return data if isinstance(data.get("env_config"), Mapping) else None
