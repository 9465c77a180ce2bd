"""The files of a run directory, named once: what training, evaluation and the reports write and read.

A low module (it imports nothing of the package), so the trainer's writers and the reports' readers agree on
the names without the reports importing the trainer.
"""

from __future__ import annotations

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

EPISODES_CSV = "episodes.csv"
EVAL_JSON = "eval.json"  # the final evaluation (``train.final_eval`` or ``uav-snn-eval``)
EVAL_HISTORY_CSV = "eval_history.csv"  # the periodic evaluations during training
SUMMARY_JSON = "summary.json"
METRICS_CSV = "metrics.csv"  # logger=csv: step,key,value
CHECKPOINTS_DIR = "checkpoints"
LAST_CHECKPOINT = "checkpoints/last.pt"  # every train.checkpoint_every episodes and on a signal; resume reads it
HYDRA_CONFIG = ".hydra/config.yaml"
HYDRA_OVERRIDES = ".hydra/overrides.yaml"
FINAL_CHECKPOINT = "checkpoints/final.pt"
LAST_CHECKPOINT = "checkpoints/last.pt"  # every train.checkpoint_every episodes and on a stop signal
FLIGHTS_GIF = "flights.gif"  # an animation of evaluation flights, when one was rendered
REPORT_MD = "report.md"
FIGURES_DIR = "figures"
