"""Evaluate a checkpoint (or a baseline) into ``RUN/eval.json``: what ``uav-snn-eval`` and the trainer's final
evaluation both run. Prints nothing; the command-line layer shows the table."""

from __future__ import annotations

from pathlib import Path

from uav_snn_rl.envs import EnvSpec
from uav_snn_rl.envs.refusals import require
from uav_snn_rl.evaluation.evaluate import EVAL_EPISODES, KEPT_TRAJECTORIES, POLICIES, evaluate
from uav_snn_rl.runfiles import EVAL_JSON, write_json


def evaluate_run(
    run_dir: str | Path,
    policy: str = "learned",
    checkpoint: str | None = None,
    spec: EnvSpec | None = None,
    episodes: int = EVAL_EPISODES,
    deterministic: bool = True,
    baselines: bool = True,
    seed: int = 0,
    trajectories: int = KEPT_TRAJECTORIES,
    progress=None,
    device: str = "cpu",
) -> dict:
    """Evaluate ``policy`` (``learned`` needs ``checkpoint``) on ``episodes`` episodes at once; with
    ``baselines`` the PD and random controllers fly the same episodes beside it. Writes ``run_dir/eval.json``.
    ``spec``: the env flown (:func:`eval_spec`); None: the checkpoint's own on its held-out ranges (the paper
    task for a baseline), a given one must be one the checkpoint's policy reads. ``progress``: see
    :func:`~uav_snn_rl.evaluation.evaluate.evaluate` (the learned pass only); ``device``: where the learned
    policy and its env run (the baselines fly on the CPU)."""
    _check_arguments(policy, episodes)
    actor = None
    if policy == "learned":
        if not checkpoint:
            raise ValueError("policy=learned needs checkpoint=PATH")
        from uav_snn_rl.policy import load_actor

        actor, stored, _ = load_actor(checkpoint)
        if spec is None:
            spec = stored.overridden(ranges="heldout")
        stored.check_policy_reads(spec)
        actor.to(device)
    spec = EnvSpec(ranges="heldout") if spec is None else spec
    kw = dict(episodes=episodes, seed=seed, trajectories=trajectories)
    results = evaluate(policy, spec, actor=actor, deterministic=deterministic, progress=progress, **kw)
    results["checkpoint"] = checkpoint
    if policy == "learned" and baselines:
        results["baselines"] = {name: evaluate(name, spec, **kw) for name in ("pd", "random")}
    out = Path(run_dir) / EVAL_JSON
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, results)
    results["path"] = str(out)
    return results


def eval_spec(
    checkpoint: str | None = None, task=None, body=None, ranges: str = "heldout", window_size=None
) -> EnvSpec:
    """The env ``uav-snn-eval`` flies: a checkpoint's own with the overrides given (each applies or is refused
    in one line naming the key, :meth:`EnvSpec.from_checkpoint`), or without one a baseline's (the paper task,
    the point mass and the opening size 20 unless given)."""
    if checkpoint:
        return EnvSpec.from_checkpoint(checkpoint, task=task, body=body, ranges=ranges, window_size=window_size)
    given = {k: v for k, v in (("task", task), ("body", body), ("window_size", window_size)) if v is not None}
    return EnvSpec(ranges=ranges, **given)


def _check_arguments(policy: str, episodes: int) -> None:
    require(policy in POLICIES, "policy", policy, f"one of {', '.join(POLICIES)}")
    require(episodes >= 1, "episodes", episodes, ">= 1")
