"""``uav-snn-eval``: evaluate a checkpoint (or a baseline) and write ``eval.json`` into the run dir.

uav-snn-eval checkpoint=outputs/paper/.../checkpoints/final.pt episodes=1000
uav-snn-eval policy=pd episodes=1000 hydra.run.dir=runs/pd
uav-snn-eval checkpoint=PATH deterministic=false        # the stochastic policy
uav-snn-eval checkpoint=PATH video=8                    # also flights.gif (and .mp4 with ffmpeg) of 8 flights
uav-snn-eval checkpoint=PATH ranges=train               # a task-family level on its training ranges
uav-snn-eval policy=pd task=offsets                     # the layout planner on a level's held-out ranges
uav-snn-eval policy=pd body=quadrotor task=offsets      # the quadrotor's geometric controller there
uav-snn-eval checkpoint=PATH quantize=int8              # also int8 weights + 16-bit fixed-point states
uav-snn-eval policy=nir nir=P.nir nir_runtime=norse checkpoint=PATH quantize=int8   # a NIR runtime (docs/deploy.md)
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig

from uav_snn_rl.cli.helptext import register as register_help
from uav_snn_rl.evaluation.evaluate import EVAL_EPISODES, KEPT_TRAJECTORIES
from uav_snn_rl.runfiles import FLIGHTS_GIF
from uav_snn_rl.runtime import device_problem


@dataclass
class EvalConfig:
    checkpoint: Optional[str] = None  # a training checkpoint (needed for policy=learned)
    policy: str = "learned"  # learned | pd | random | nir (an exported graph: nir=, nir_runtime=)
    episodes: int = EVAL_EPISODES  # episodes, all run at once in one batched env
    window_size: Optional[float] = None  # opening size of the evaluated task (None: the checkpoint's env.window_size)
    deterministic: bool = True  # learned policy: the mean action (true) or a sample (false)
    baselines: bool = True  # also evaluate pd and random beside the learned policy
    seed: int = 0  # seeds the evaluation env (start states) and the random baseline
    task: Optional[Any] = None  # task=NAME (a level of conf/task/) or task.KEY=V (on the checkpoint's level; None: it)
    ranges: str = "heldout"  # task family: the level's train or (wider, never trained on) heldout ranges
    body: Optional[str] = None  # point_mass | quadrotor | x500 (None: the checkpoint's; the point mass for a baseline)
    trajectories: int = KEPT_TRAJECTORIES  # trajectories kept for the 3-D plot
    video: int = 0  # > 0: write RUN/flights.gif (and flights.mp4 when ffmpeg is present) of this many flights
    nir: Optional[str] = None  # policy=nir: an exported .nir graph (uav-snn-export-nir form=norse|rockpool)
    nir_runtime: Optional[str] = None  # policy=nir: the NIR runtime that flies it (norse | rockpool)
    quantize: str = "none"  # int8: also int8 weights (and 16-bit fixed-point states for our own actor)
    threads: int = 0  # torch threads (0: torch's default)
    device: str = "cpu"  # torch device of the learned policy and its env (e.g. cuda); baselines fly on the CPU
    progress: bool = True  # show a progress bar with the success rate so far


ConfigStore.instance().store(name="eval_schema", node=EvalConfig)
register_help("eval", EvalConfig)  # --help: conf/eval.yaml's hydra.help.template


def print_table(results: dict) -> None:
    rows = [results] + list(results.get("baselines", {}).values())
    print(f"\n{'policy':<10}{'success':>9}{'95% CI':>17}{'reward':>9}{'windows':>9}{'steps':>8}{'steps(succ)':>12}")
    for r in rows:
        lo, hi = r["success_ci95"]
        ss = r["mean_steps_success"]
        print(
            f"{r['policy']:<10}{100 * r['success_rate']:>8.1f}%{f'[{100 * lo:.1f}, {100 * hi:.1f}]':>17}"
            f"{r['mean_reward']:>9.1f}{r['mean_windows_passed']:>9.2f}{r['mean_steps']:>8.1f}"
            f"{(f'{ss:.1f}' if ss is not None else '-'):>12}"
        )
    for r in rows:
        print(f"  {r['policy']:<8} events: " + ", ".join(f"{k} {v}" for k, v in r["events"].items()))
    if "success_by_demand" in results:  # a level: success against the sharpest lateral move a layout asks for
        print("  success by lateral demand (lateral move / plane spacing; episodes; steps of the successes):")
        for r in rows:
            cells = (_demand_cell(b) for b in r.get("success_by_demand", []))
            print(f"  {r['policy']:<8} " + ", ".join(cells))
    if results["time_optimal_steps"] is not None:  # the point mass's bound (None for another body)
        print(
            f"  time-optimal flight: {results['time_optimal_steps']} steps at full thrust, "
            f"{results['time_optimal_steps_paper_mean']} with the paper's doubly squashed mean"
        )
    if "spikes" in results:
        print(
            "\nspikes per decision / firing rate per step / temporal sparsity / silent neurons "
            f"({results['spikes']['time_base']})"
        )
        for name, s in results["spikes"].items():
            if isinstance(s, dict):
                print(
                    f"  {name}: {s['spikes_per_decision']:.1f} / {s['firing_rate_per_step']:.3f} / "
                    f"{s['temporal_sparsity']:.2f} / {s['silent_fraction']:.2f}"
                )
    if "energy" in results:
        e = results["energy"]
        snn = f"SNN {e['snn_pj_per_decision']:.0f} pJ vs " if "snn_pj_per_decision" in e else ""
        print(f"\nenergy per decision (estimate): {snn}ANN {e['ann_pj_per_decision']:.0f} pJ\n  {e['formula']}")


def _demand_cell(b: dict) -> str:
    lo, hi = b["demand"]
    span = f"[{lo:g}, {hi:g})" if hi is not None else f">= {lo:g}"
    steps = b.get("mean_steps_success")
    return f"{span} {100 * b['success_rate']:.1f}% ({b['episodes']}; {f'{steps:.0f}' if steps is not None else '-'})"


def print_rows(rows: list[dict]) -> None:
    """The deployment table: one row per NIR runtime or PyTorch, and precision, on the same episodes."""
    print(
        f"\n{'policy':<18}{'success':>9}{'steps(succ)':>12}{'spikes/decision':>18}{'SynOps':>9}{'pJ':>7}{'max|da|':>10}"
    )
    for r in rows:
        spikes = r.get("spikes", {})
        per = " / ".join(f"{v['spikes_per_decision']:.1f}" for k, v in spikes.items() if k.startswith("layer"))
        e, ss, d = r.get("energy", {}), r.get("mean_steps_success"), r.get("max_action_diff")
        print(
            f"{r['policy']:<18}{100 * r['success_rate']:>8.1f}%{(f'{ss:.2f}' if ss is not None else '-'):>12}"
            f"{per:>18}{e.get('snn_synops', float('nan')):>9.1f}{e.get('snn_pj_per_decision', float('nan')):>7.0f}"
            f"{(f'{d:.2e}' if d is not None else '-'):>10}"
        )
        if "runtime_synops_per_decision" in r:
            print(f"  {'':<16}SynOps counted inside the NIR runtime: {r['runtime_synops_per_decision']:.1f}")
        if r.get("spike_flips") is not None:
            flips = ", ".join(f"layer{i + 1} {n}" for i, n in enumerate(r["spike_flips"]))
            print(f"  {'':<16}mean |da| {r['mean_action_diff']:.2e}; spikes unlike PyTorch's: {flips}")


def run_nir_eval(cfg, run_dir: str) -> dict:
    from uav_snn_rl.export.deploy import evaluate_nir

    if not cfg.nir or not cfg.nir_runtime:
        raise ValueError("policy=nir needs nir=PATH and nir_runtime=NAME (norse | rockpool)")
    results = evaluate_nir(
        run_dir,
        cfg.nir,
        cfg.nir_runtime,
        cfg.checkpoint,
        cfg.quantize,
        cfg.episodes,
        cfg.seed,
        cfg.ranges,
        body=cfg.body,
        task=cfg.task,
        window_size=cfg.window_size,
    )
    print(f"task {results['task']}, {results['episodes']} episodes, seed {results['seed']}")
    print_rows(results["rows"])
    print(f"\nwrote {results['path']}")
    return results


def run_eval(cfg, run_dir: str) -> dict:
    from uav_snn_rl.envs.refusals import require
    from uav_snn_rl.evaluation.run import eval_spec, evaluate_run
    from uav_snn_rl.export.quantize import check_quantize
    from uav_snn_rl.runtime import apply_runtime

    problem = device_problem(cfg.device)
    require(problem is None, "device", cfg.device, problem or "")
    check_quantize(cfg.quantize)
    if cfg.quantize != "none" and cfg.policy not in ("learned", "nir"):
        raise ValueError(f"quantize={cfg.quantize} needs a spiking policy (learned or nir), not policy={cfg.policy}")
    if (cfg.nir or cfg.nir_runtime) and cfg.policy != "nir":
        raise ValueError(f"nir= and nir_runtime= are for policy=nir, not policy={cfg.policy}")
    if cfg.policy == "nir":
        apply_runtime(cfg.threads)
        return run_nir_eval(cfg, run_dir)
    require(cfg.video >= 0, "video", cfg.video, ">= 0 (flights in the animation)")
    # the env flown: the checkpoint's own (or a baseline's), with every override given applied or refused
    spec = eval_spec(
        cfg.checkpoint if cfg.policy == "learned" else None, cfg.task, cfg.body, cfg.ranges, cfg.window_size
    )
    apply_runtime(cfg.threads)  # and the allocator tuning: the batched evaluation's large activations
    bar = _EvalBar(cfg.episodes) if cfg.progress else None
    try:
        results = evaluate_run(
            run_dir,
            policy=cfg.policy,
            checkpoint=cfg.checkpoint,
            spec=spec,
            episodes=cfg.episodes,
            deterministic=cfg.deterministic,
            baselines=cfg.baselines,
            seed=cfg.seed,
            trajectories=max(cfg.trajectories, cfg.video),
            progress=bar,
            device=cfg.device,
        )
    finally:
        if bar is not None:
            bar.close()
    print_table(results)
    if cfg.quantize == "int8" and cfg.policy == "learned":
        results = _add_int8(cfg, results, spec)
    print(f"\nwrote {results['path']}")
    if cfg.video:
        write_video(results, run_dir, cfg.video, spec)
    return results


def _add_int8(cfg, results: dict, spec) -> dict:
    """quantize=int8: the same episodes with int8 weights and fixed-point states, beside float32 (in eval.json)."""
    import json

    from uav_snn_rl.export.deploy import quantized_rows, result_row

    rows = [result_row("pytorch float32", results)] + quantized_rows(cfg.checkpoint, spec, cfg.episodes, cfg.seed)
    print_rows(rows)
    results["quantized"] = rows
    Path(results["path"]).write_text(json.dumps({k: v for k, v in results.items() if k != "path"}, indent=1))
    return results


def write_video(results: dict, run_dir: str, flights: int, spec) -> None:
    """Animate the first ``flights`` evaluated flights (of the env ``spec``) into RUN/flights.gif (and .mp4 with
    ffmpeg)."""
    from uav_snn_rl.envs.render import ffmpeg_missing_message, write_flights_animation

    paths = write_flights_animation(results["trajectories"][:flights], spec, Path(run_dir) / FLIGHTS_GIF)
    for path in paths:
        print(f"wrote {path}")
    if not any(str(p).endswith(".mp4") for p in paths):
        print(ffmpeg_missing_message())


class _EvalBar:
    """Progress over the episodes that have ended, with the success rate among them: a bar on a terminal, else
    a line at the first step and one per tenth of the episodes (a log stays a few lines)."""

    def __init__(self, episodes: int):
        self.episodes, self.progress = episodes, None  # opened at the first step: a bad input errs before it

    def __call__(self, step: int, ended: int, successes: int) -> None:
        if self.progress is None:
            from uav_snn_rl.training.progress import TrainProgress

            bar = sys.stderr.isatty()
            self.progress = TrainProgress(bar, self.episodes, 0, "episode", label="eval", success_of="so far")
        rate = successes / ended if ended else None
        self.progress.update(ended - self.progress.done, success=rate)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.close()


@hydra.main(version_base="1.3", config_path="pkg://uav_snn_rl.conf", config_name="eval")
def _main(cfg) -> None:
    from uav_snn_rl.checkpoint import CheckpointError
    from uav_snn_rl.export.nir_export import MissingDependencyError

    try:
        run_eval(cfg, HydraConfig.get().runtime.output_dir)
    except (ValueError, CheckpointError, MissingDependencyError) as exc:  # the last: a NIR runtime not installed
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    # the NIR runtime was runtime=NAME until conf/runtime/ (training's speed switches) kept the word for itself
    old = next((a for a in sys.argv[1:] if a.startswith("runtime=")), None)
    if old is not None:
        print(f"error: {old} is now nir_{old}", file=sys.stderr)
        sys.exit(2)
    _main()


if __name__ == "__main__":
    main()
