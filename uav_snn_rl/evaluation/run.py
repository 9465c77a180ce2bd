"""Evaluate a checkpoint (or a baseline) into ``RUN/eval.json``: what ``uav-snn-eval`` and the trainer's final
evaluation both run. Prints nothing; the command-line layer shows the table."""

from __future__ import annotations

import json
from pathlib import Path

from uav_snn_rl.envs.dynamics import FINAL_WINDOW_SIZE, TaskParams
from uav_snn_rl.evaluation.evaluate import EVAL_EPISODES, KEPT_TRAJECTORIES, POLICIES, evaluate
from uav_snn_rl.runfiles import EVAL_JSON


def evaluate_run(
    run_dir: str | Path,
    policy: str = "learned",
    checkpoint: str | None = None,
    episodes: int = EVAL_EPISODES,
    window_size: float | None = None,
    deterministic: bool = True,
    baselines: bool = True,
    seed: int = 0,
    trajectories: int = KEPT_TRAJECTORIES,
    progress=None,
) -> dict:
    """Evaluate ``policy`` (``learned`` needs ``checkpoint``) on ``episodes`` episodes at once; with
    ``baselines`` the PD and random controllers fly the same episodes beside it. Writes ``run_dir/eval.json``.
    ``window_size`` None: the checkpoint's own ``env.window_size`` (the task it was trained for), else the
    spec's. ``progress``: see :func:`~uav_snn_rl.evaluation.evaluate.evaluate` (the learned pass only)."""
    if policy not in POLICIES:
        raise ValueError(f"policy={policy!r} is invalid: must be one of {', '.join(POLICIES)}")
    if episodes < 1:
        raise ValueError(f"episodes={episodes!r} is invalid: must be >= 1")
    actor, params = None, TaskParams()
    if policy == "learned":
        if not checkpoint:
            raise ValueError("policy=learned needs checkpoint=PATH")
        from uav_snn_rl.policy import load_actor

        actor, params, data = load_actor(checkpoint)
        if window_size is None:
            window_size = dict(data.get("env_config") or {}).get("window_size", FINAL_WINDOW_SIZE)
    window_size = FINAL_WINDOW_SIZE if window_size is None else float(window_size)
    params.check_window_size(window_size)
    kw = dict(params=params, episodes=episodes, window_size=window_size, seed=seed, trajectories=trajectories)
    results = evaluate(policy, actor=actor, deterministic=deterministic, progress=progress, **kw)
    results["checkpoint"] = checkpoint
    if policy == "learned" and baselines:
        results["baselines"] = {name: evaluate(name, **kw) for name in ("pd", "random")}
    out = Path(run_dir) / EVAL_JSON
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    results["path"] = str(out)
    return results
