"""The deployment table of docs/results.md from ``uav-snn-eval policy=nir ... quantize=int8`` run directories.

One markdown row per evaluated row (runtime or PyTorch, float32 or int8) of each run's eval.json: success,
mean flight length of the successful episodes and of all, the largest and mean env-action difference to the float32
PyTorch policy on the same observations, spikes per decision per hidden layer, spikes unlike the PyTorch
policy's, SynOps per decision (our energy formula's; counted inside the runtime), energy per decision.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from uav_snn_rl.reporting.tables import markdown_row
from uav_snn_rl.runfiles import read_eval

HEAD = (
    "task, output head",
    "row",
    "success [95% CI]",
    "steps (successful)",
    "steps (all)",
    "max / mean action diff",
    "spikes per decision (layer 1 / 2)",
    "spikes unlike PyTorch's (layer 1 / 2)",
    "SynOps per decision (formula / inside runtime)",
    "energy per decision",
)


def _cells(run: dict, r: dict) -> list[str]:
    spikes = [v["spikes_per_decision"] for k, v in r["spikes"].items() if k.startswith("layer")]
    lo, hi = r["success_ci95"]
    e = r["energy"]
    inside = r.get("runtime_synops_per_decision")
    flips = r.get("spike_flips")
    head = "LIF" if run["metadata"].get("head_reset") == "subtract" else "LI"
    return [
        f"{run['task']}, {head} head",
        r["policy"],
        f"{100 * r['success_rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]",
        f"{r['mean_steps_success']:.2f}" if r.get("mean_steps_success") is not None else "-",
        f"{r['mean_steps']:.2f}",
        f"{r['max_action_diff']:.1e} / {r['mean_action_diff']:.1e}" if "max_action_diff" in r else "0 (itself)",
        " / ".join(f"{s:.2f}" for s in spikes),
        " / ".join(str(n) for n in flips) if flips is not None else "-",
        f"{e['snn_synops']:.1f}" + (f" / {inside:.1f}" if inside is not None else ""),
        f"{e['snn_pj_per_decision'] / 1000:.2f} nJ",
    ]


def deploy_table(run_dirs: Sequence[str | Path]) -> list[str]:
    """The header and one row per evaluated row of each run; a ValueError naming a run's eval.json that is not a
    deployment evaluation's."""
    lines = [markdown_row(HEAD), "|" + "---|" * len(HEAD)]
    seen = set()
    for d in run_dirs:
        run = read_eval(d, required=("rows", "checkpoint", "task", "metadata"))
        for r in run["rows"]:
            key = (run["checkpoint"], r["policy"])
            if r["policy"].startswith("pytorch") and key in seen:
                continue  # the PyTorch rows of another runtime's run on the same checkpoint (the same numbers)
            seen.add(key)
            lines.append(markdown_row(_cells(run, r)))
    return lines
