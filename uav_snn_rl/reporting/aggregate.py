"""``uav-snn-aggregate SWEEP_DIR``: a multi-seed sweep, one row per configuration, with 95% intervals over seeds.

Every directory under SWEEP_DIR holding ``episodes.csv`` and ``.hydra/overrides.yaml`` is a run. Runs are grouped
by their overrides without ``seed`` (nor ``resume``, ``logger*``, ``train.progress``, ``train.report`` and
``hydra*``, which do not change what is learned). Per group, over its seeds:

* training success (%) of the last block: episodes 2001-3000 when the run has reached them, else the last 20%
  of its episodes (the table says which);
* evaluation success (%) from ``RUN/eval.json`` when present;
* episodes to 90% rolling success: the first episode e >= 100 where episodes e-99..e succeed >= 90% of the
  time (averaged over the seeds that got there; blank when none did);
* the lowest rolling success (%) after that episode: how far a run falls back once it has flown well; and the
  same over the episodes at the final opening size only (after the curriculum);
* wall time (``summary.json`` ``wall_time_s``);
* spikes per decision (summed over the hidden layers) and estimated energy per decision (SNN pJ, else ANN pJ),
  from ``eval.json``.

Each is the mean with a 95% percentile-bootstrap interval over seeds (``reporting.stats.INTERVAL_METHOD``: within
the seeds' lowest and highest values); with one seed, just the value.
Writes ``SWEEP_DIR/aggregate.md``, ``aggregate.csv`` and ``aggregate_curves.png``.
"""

from __future__ import annotations

from pathlib import Path

from uav_snn_rl.reporting.figures import plot_group_curves
from uav_snn_rl.reporting.runs import find_runs, group_runs
from uav_snn_rl.reporting.tables import sweep_name, write_aggregate_csv, write_aggregate_markdown
from uav_snn_rl.runfiles import EPISODES_CSV, HYDRA_OVERRIDES

OUTPUTS = {"md": "aggregate.md", "csv": "aggregate.csv", "png": "aggregate_curves.png"}  # written into SWEEP_DIR


class AggregateError(ValueError):
    """A user error (no such directory, no runs): one line on stderr, exit status 2."""


def aggregate(sweep_dir: str | Path, progress: bool | None = None, notify=None) -> dict[str, Path]:
    """Write the three aggregate files into ``sweep_dir``; return their paths. ``progress``: show a progress bar
    while reading the runs (None: when stderr is a terminal); ``notify(line)``: told of each incomplete run."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise AggregateError(f"sweep directory {str(sweep_dir)!r} does not exist")
    runs = find_runs(sweep_dir, progress, notify)
    if not runs:
        raise AggregateError(
            f"no runs under {str(sweep_dir)!r} (a run is a directory holding {EPISODES_CSV} and {HYDRA_OVERRIDES})"
        )
    groups, shared = group_runs(runs)
    out = {kind: sweep_dir / name for kind, name in OUTPUTS.items()}
    write_aggregate_markdown(sweep_dir, groups, shared, out["md"], OUTPUTS["png"])
    write_aggregate_csv(groups, out["csv"])
    plot_group_curves(groups, out["png"], f"Rolling training success per configuration: {sweep_name(sweep_dir)}")
    return out
