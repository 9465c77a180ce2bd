"""Run outputs: the per-episode CSV (flushed row by row) and the metrics logger (W&B offline, CSV, none)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from uav_snn_rl.envs.refusals import refuse
from uav_snn_rl.runfiles import EPISODE_COLUMNS, EVAL_HISTORY_COLUMNS, METRICS_CSV, SUMMARY_JSON, write_json


class EpisodeLog:
    """``episodes.csv``: one row per finished episode, flushed as it goes (a killed run loses nothing).

    ``keep_first`` truncates an existing file to its first N episodes (resume: no duplicate, none missing).
    """

    def __init__(self, path: str | os.PathLike, keep_first: int | None = None):
        self.path = Path(path)
        rows = []
        if keep_first is not None and self.path.exists():
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f)][:keep_first]
        self.kept = rows  # the rows kept from an earlier segment (resume), as read
        self._file = open(self.path, "w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=EPISODE_COLUMNS)
        self._writer.writeheader()
        for r in rows:
            self._writer.writerow(r)
        self._file.flush()

    def write(self, row: dict) -> None:
        self._writer.writerow({k: row[k] for k in EPISODE_COLUMNS})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class EvalHistory:
    """``eval_history.csv``: one row per periodic evaluation, appended and flushed as it goes."""

    COLUMNS = EVAL_HISTORY_COLUMNS

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.rows: list[dict] = []

    def append(self, row: dict) -> None:
        self.rows.append(row)
        with open(self.path, "a") as f:
            if f.tell() == 0:
                f.write(",".join(self.COLUMNS) + "\n")
            f.write(",".join(str(row[k]) for k in self.COLUMNS) + "\n")


WANDB_MODES = ("offline", "online", "disabled")


def check_wandb_mode(mode: str, environ=os.environ, netrc_path: str | None = None) -> None:
    """``logger.mode`` is one of :data:`WANDB_MODES`; ``online`` needs an API key (``WANDB_API_KEY`` or ``wandb
    login``'s netrc entry), else one line says how to get one or to sync an offline run later (nothing is sent
    to find out)."""
    if mode not in WANDB_MODES:
        refuse("logger.mode", mode, f"one of {', '.join(WANDB_MODES)}")
    if mode != "online" or environ.get("WANDB_API_KEY"):
        return
    import netrc

    host = environ.get("WANDB_BASE_URL", "https://api.wandb.ai").split("://")[-1].split("/")[0]
    try:
        if netrc.netrc(netrc_path).authenticators(host):
            return
    except (FileNotFoundError, netrc.NetrcParseError):
        pass
    raise ValueError(
        "logger.mode=online is invalid without a W&B API key: set WANDB_API_KEY or run `wandb login`, "
        "or keep logger.mode=offline and upload later with `wandb sync RUN_DIR/wandb/offline-run-*`"
    )


class MetricsLogger:
    """A thin front over TorchRL-style scalar logging: ``log(dict, step)``.

    Ours rather than ``torchrl.record.loggers``: W&B must resume the same offline run by id after a kill (the
    checkpoint keeps the id), ``summary.json`` is written beside it for every backend, and ``metrics.csv`` is
    one ``step,key,value`` file that the tests and tools read (TorchRL's CSV logger writes a file per key).

    ``wandb`` runs in offline mode by default (files under ``RUN_DIR/wandb``, resumable by run id), ``csv``
    writes ``metrics.csv`` lines of JSON-free ``step,key,value``, ``none`` drops everything.
    """

    def __init__(
        self,
        name: str,
        run_dir: Path,
        config: dict,
        project: str = "uav-snn-rl",
        mode: str = "offline",
        group: str | None = None,
        run_id: str | None = None,
    ):
        self.name, self.run_dir = name, Path(run_dir)
        self.run_id = run_id
        self._wandb = None
        self._csv = None
        if name == "wandb":
            check_wandb_mode(mode)
            os.environ.setdefault("WANDB_SILENT", "true")
            if mode == "offline":
                os.environ["WANDB_MODE"] = "offline"
            import secrets

            import wandb

            self.run_id = run_id or secrets.token_hex(4)
            self._wandb = wandb.init(
                project=project,
                dir=str(self.run_dir),
                config=config,
                mode=mode,
                group=group,
                id=self.run_id,
                resume="allow",
                reinit="finish_previous",
            )
        elif name == "csv":
            path = self.run_dir / METRICS_CSV
            new = not path.exists()
            self._csv = open(path, "a", newline="")
            if new:
                self._csv.write("step,key,value\n")

    def log(self, metrics: dict, step: int) -> None:
        if self._wandb is not None:
            self._wandb.log(dict(metrics), step=int(step))
        elif self._csv is not None:
            for k, v in metrics.items():
                self._csv.write(f"{int(step)},{k},{float(v)!r}\n")
            self._csv.flush()

    def summary(self, values: dict) -> None:
        if self._wandb is not None:
            self._wandb.summary.update(values)
        write_json(self.run_dir / SUMMARY_JSON, values, indent=2)

    def close(self) -> None:
        if self._wandb is not None:
            self._wandb.finish()
        if self._csv is not None:
            self._csv.close()
