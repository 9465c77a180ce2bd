"""``uav-snn-eval``: evaluate a checkpoint (or a baseline) and write ``eval.json`` into the run dir.

    uav-snn-eval checkpoint=outputs/paper/.../checkpoints/final.pt episodes=1000
    uav-snn-eval policy=pd episodes=1000 hydra.run.dir=runs/pd
    uav-snn-eval checkpoint=PATH deterministic=false        # the stochastic policy
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import hydra
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from uav_snn_rl.train import CONF_DIR


@dataclass
class EvalConfig:
    checkpoint: Optional[str] = None  # a training checkpoint (needed for policy=learned)
    policy: str = "learned"  # learned | pd | random
    episodes: int = 1000  # episodes, all run at once in one batched env
    window_size: float = 20.0  # opening size of the evaluated task
    deterministic: bool = True  # learned policy: the mean action (true) or a sample (false)
    baselines: bool = True  # also evaluate pd and random beside the learned policy
    seed: int = 0  # seeds the evaluation env (start states) and the random baseline
    trajectories: int = 20  # trajectories kept for the 3-D plot
    threads: int = 0  # torch threads (0: torch's default)


ConfigStore.instance().store(name="eval_schema", node=EvalConfig)


def print_table(results: dict) -> None:
    rows = [results] + list(results.get("baselines", {}).values())
    print(f"\n{'policy':<10}{'success':>9}{'95% CI':>17}{'reward':>9}{'windows':>9}{'steps':>8}{'steps(succ)':>12}")
    for r in rows:
        lo, hi = r["success_ci95"]
        ss = r["mean_steps_success"]
        print(f"{r['policy']:<10}{100 * r['success_rate']:>8.1f}%{f'[{100 * lo:.1f}, {100 * hi:.1f}]':>17}"
              f"{r['mean_reward']:>9.1f}{r['mean_windows_passed']:>9.2f}{r['mean_steps']:>8.1f}"
              f"{(f'{ss:.1f}' if ss is not None else '-'):>12}")
    for r in rows:
        print(f"  {r['policy']:<8} events: " + ", ".join(f"{k} {v}" for k, v in r["events"].items()))
    print(f"  time-optimal flight: {results['time_optimal_steps']} steps at full thrust, "
          f"{results['time_optimal_steps_paper_mean']} with the paper's doubly squashed mean")
    if "spikes" in results:
        print("\nspikes per decision / firing rate per step / temporal sparsity / silent neurons "
              f"({results['spikes']['time_base']})")
        for name, s in results["spikes"].items():
            if isinstance(s, dict):
                print(f"  {name}: {s['spikes_per_decision']:.1f} / {s['firing_rate_per_step']:.3f} / "
                      f"{s['temporal_sparsity']:.2f} / {s['silent_fraction']:.2f}")
    if "energy" in results:
        e = results["energy"]
        snn = f"SNN {e['snn_pj_per_decision']:.0f} pJ vs " if "snn_pj_per_decision" in e else ""
        print(f"\nenergy per decision (estimate): {snn}ANN {e['ann_pj_per_decision']:.0f} pJ\n  {e['formula']}")


def run_eval(cfg, run_dir: str) -> dict:
    from uav_snn_rl.policy import load_actor
    from uav_snn_rl.evaluation.evaluate import POLICIES, evaluate
    from uav_snn_rl.envs.dynamics import TaskParams

    if cfg.policy not in POLICIES:
        raise ValueError(f"policy={cfg.policy!r} is invalid: must be one of {', '.join(POLICIES)}")
    if cfg.episodes < 1:
        raise ValueError(f"episodes={cfg.episodes!r} is invalid: must be >= 1")
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    from uav_snn_rl.training.memory import tune_malloc

    tune_malloc()  # the batched evaluation's large activations (see training/memory.py)
    actor, params = None, TaskParams()
    if cfg.policy == "learned":
        if not cfg.checkpoint:
            raise ValueError("policy=learned needs checkpoint=PATH")
        actor, params, _ = load_actor(cfg.checkpoint)
    params.check_window_size(cfg.window_size)
    kw = dict(params=params, episodes=cfg.episodes, window_size=cfg.window_size, seed=cfg.seed,
              trajectories=cfg.trajectories)
    results = evaluate(cfg.policy, actor=actor, deterministic=cfg.deterministic, **kw)
    results["checkpoint"] = cfg.checkpoint
    if cfg.policy == "learned" and cfg.baselines:
        results["baselines"] = {name: evaluate(name, **kw) for name in ("pd", "random")}
    out = Path(run_dir) / "eval.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print_table(results)
    print(f"\nwrote {out}")
    return results


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="eval")
def _main(cfg) -> None:
    from uav_snn_rl.checkpoint import CheckpointError

    try:
        run_eval(cfg, HydraConfig.get().runtime.output_dir)
    except (ValueError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
