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
    task=None,
    ranges: str = "heldout",
    device: str = "cpu",
    body: str | None = None,
) -> dict:
    """Evaluate ``policy`` (``learned`` needs ``checkpoint``) on ``episodes`` episodes at once; with
    ``baselines`` the PD and random controllers fly the same episodes beside it. Writes ``run_dir/eval.json``.
    ``window_size`` None: the checkpoint's own ``env.window_size`` (the task it was trained for), else the
    spec's. ``progress``: see :func:`~uav_snn_rl.evaluation.evaluate.evaluate` (the learned pass only).
    ``task`` None: the checkpoint's level (the paper task for a baseline); ``ranges``: that level's
    ``train`` or ``heldout`` ranges (the paper task has none); ``device``: where the learned policy and its
    env run (the baselines fly on the CPU); ``body`` None: the checkpoint's (the point mass for a baseline)."""
    from uav_snn_rl.envs import task_from

    _check_arguments(policy, episodes, ranges)
    actor, params = None, TaskParams()
    if policy == "learned":
        if not checkpoint:
            raise ValueError("policy=learned needs checkpoint=PATH")
        from uav_snn_rl.policy import checkpoint_body, checkpoint_task, load_actor

        actor, params, data = load_actor(checkpoint)
        if body is not None and body != checkpoint_body(data):
            raise ValueError(f"body={body!r} but the checkpoint was trained with body={checkpoint_body(data)!r}")
        body = checkpoint_body(data)
        actor.to(device)
        trained = checkpoint_task(data)
        if task is not None and task_from(task).name != trained.name:
            raise ValueError(f"task={task_from(task).name!r} but the checkpoint was trained on task={trained.name!r}")
        task = trained
        if window_size is None:
            window_size = dict(data.get("env_config") or {}).get("window_size", FINAL_WINDOW_SIZE)
    window_size = FINAL_WINDOW_SIZE if window_size is None else float(window_size)
    params.check_window_size(window_size)
    task = task_from(task)
    kw = dict(params=params, episodes=episodes, window_size=window_size, seed=seed, trajectories=trajectories)
    kw.update(task=task, ranges=ranges, body=body or "point_mass")
    results = evaluate(policy, actor=actor, deterministic=deterministic, progress=progress, **kw)
    results["checkpoint"] = checkpoint
    if policy == "learned" and baselines:
        results["baselines"] = {name: evaluate(name, **kw) for name in ("pd", "random")}
    out = Path(run_dir) / EVAL_JSON
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    results["path"] = str(out)
    return results


def _check_arguments(policy: str, episodes: int, ranges: str) -> None:
    from uav_snn_rl.envs.tasks import RANGE_SETS

    if ranges not in RANGE_SETS:
        raise ValueError(f"ranges={ranges!r} is invalid: must be one of {', '.join(RANGE_SETS)}")
    if policy not in POLICIES:
        raise ValueError(f"policy={policy!r} is invalid: must be one of {', '.join(POLICIES)}")
    if episodes < 1:
        raise ValueError(f"episodes={episodes!r} is invalid: must be >= 1")
