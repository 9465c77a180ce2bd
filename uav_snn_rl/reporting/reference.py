"""The reference implementation's training log: parsing the original text log and loading its packaged CSV.

The text log lives outside the package; ``tools/make_reference_csv.py`` turns it into the compact
``uav_snn_rl/data/reference_training_log.csv`` so that reports never read ``../shared`` at run time.
"""

from __future__ import annotations

import csv
import os
import re
from importlib.resources import files
from pathlib import Path

from uav_snn_rl.runfiles import EPISODE_TYPES

REFERENCE_LABEL = "reference log (paper's run, SNN; training success)"  # its curve beside runs in frames
REFERENCE_COLUMNS = ("episode", "steps", "reward", "windows_passed", "success", "window_size")

_EPISODE_LINE = re.compile(
    r"^Episode\s+(?P<episode>\d+)\s+Steps:\s*(?P<steps>\d+)\s+Reward:\s*(?P<reward>-?\d+(?:\.\d+)?)"
    r"\s+Passed Windows:\s*(?P<windows>\d+)\s+Success:\s*(?P<success>Yes|No)"
    r"\s+Window Size:\s*\(\s*(?P<size>\d+(?:\.\d+)?)\s*,"
)

# TRAINING SUMMARY labels -> (key, converter); the success rate is stored as a fraction like summary().
_SUMMARY_FIELDS = {
    "Total episodes": ("episodes", int),
    "Total full successes": ("successes", int),
    "Success rate": ("success_rate", lambda s: float(s.rstrip("%")) / 100.0),
    "Average reward": ("mean_reward", float),
    "Average steps/ep": ("mean_steps", float),
    "Average windows/ep": ("mean_windows_passed", float),
    "Training time (s)": ("training_time_s", float),
}


def _read_text(path_or_text: str | os.PathLike) -> str:
    """A path (``PathLike`` or a one-line string naming an existing file) is read; anything else is the text."""
    if isinstance(path_or_text, os.PathLike) or ("\n" not in path_or_text and Path(path_or_text).is_file()):
        return Path(path_or_text).read_text(encoding="utf-8")
    return path_or_text


def parse_reference_log(path_or_text: str | os.PathLike) -> list[dict]:
    """The ``Episode ...`` lines of the reference log as rows; every other line (headers, skipped updates) is ignored.

    The window is square in the reference run, so only its first side is kept.
    """
    rows = []
    for line in _read_text(path_or_text).splitlines():
        m = _EPISODE_LINE.match(line.strip())
        if m is None:
            continue
        rows.append(
            {
                "episode": int(m["episode"]),
                "steps": int(m["steps"]),
                "reward": float(m["reward"]),
                "windows_passed": int(m["windows"]),
                "success": int(m["success"] == "Yes"),
                "window_size": float(m["size"]),
            }
        )
    return rows


def parse_reference_summary(path_or_text: str | os.PathLike) -> dict:
    """The ``TRAINING SUMMARY`` block: episodes, successes, success_rate (fraction), means and training time."""
    out = {}
    for line in _read_text(path_or_text).splitlines():
        label, sep, value = line.partition(":")
        field = _SUMMARY_FIELDS.get(label.strip()) if sep else None
        if field is not None:
            key, convert = field
            out[key] = convert(value.strip())
    return out


def load_reference() -> list[dict]:
    """The reference run's 3000 episodes from the CSV shipped inside the package."""
    data = files("uav_snn_rl") / "data" / "reference_training_log.csv"
    with data.open("r", encoding="utf-8", newline="") as f:
        return [{c: EPISODE_TYPES[c](r[c]) for c in REFERENCE_COLUMNS} for r in csv.DictReader(f)]


def write_reference_csv(rows: list[dict], path: str | os.PathLike) -> None:
    with open(path, "w", encoding="utf-8", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=REFERENCE_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
