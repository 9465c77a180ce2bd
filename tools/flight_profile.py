#!/usr/bin/env python
"""How hard a trained policy flies: the deterministic policy's thrust and speed along x, step by step.

For each checkpoint, runs ``--episodes`` deterministic episodes at 20x20 (all at once, one batched env) and
prints, at every ``--every``-th step, the mean over the episodes still flying of: the x-acceleration the env
receives (``a_x``, at most ``env.action_bound``), the x-speed before that step (``v_x``, at most ``env.v_max``),
and the policy's exploration std on x (what a sample would add). Then the mean step at which ``v_x`` first
reached 95% of ``v_max`` and the mean successful flight length. It shows where a slow flight loses time:
too little thrust while accelerating, or cruising below the speed limit.

    python tools/flight_profile.py runs/fast_snn_seed0/checkpoints/final.pt
    python tools/flight_profile.py A.pt B.pt --episodes 500 --every 4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

FAST = 0.95  # "fast": v_x at this fraction of v_max


def flight_profile(actor, params, episodes: int = 200, seed: int = 0, window_size: float = 20.0) -> dict:
    """Per-step means (over episodes still flying) of a_x, v_x and the x std; the step v_x first reached FAST of
    v_max (episodes that never did are left out) and the successful episodes' mean length."""
    import torch
    from tensordict.nn import InteractionType, set_interaction_type
    from torchrl.envs.utils import step_mdp

    from uav_snn_rl.envs import make_env

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    env = make_env(num_envs=episodes, window_size=window_size, seed=seed, params=params)
    active = torch.ones(episodes, dtype=torch.bool)
    reached = torch.full((episodes,), -1, dtype=torch.long)
    rows, lengths, success = [], torch.zeros(episodes), torch.zeros(episodes, dtype=torch.bool)
    td = env.reset()
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        for step in range(params.max_steps):
            td = actor(td)
            vx = td["state"][:, 3]
            ax = params.action_bound * torch.tanh(td["action"][:, 0])
            fast = (vx >= FAST * params.v_max) & (reached < 0) & active
            reached[fast] = step
            rows.append(
                {
                    "step": step,
                    "flying": int(active.sum()),
                    "a_x": float(ax[active].mean()),
                    "v_x": float(vx[active].mean()),
                    "std_x": float(td["scale"][active, 0].mean()),
                }
            )
            td = env.step(td)
            done = td["next", "done"].squeeze(-1) & active
            lengths[done] = td["next", "step_count"].squeeze(-1)[done].float()
            success[done] = td["next", "success"].squeeze(-1)[done]
            active &= ~done
            if not bool(active.any()):
                break
            td = step_mdp(td)
    ok = reached >= 0
    return {
        "rows": rows,
        "steps_to_95pct_vmax": float(reached[ok].float().mean()) if bool(ok.any()) else None,
        "success_rate": float(success.float().mean()),
        "mean_steps_success": float(lengths[success].mean()) if bool(success.any()) else None,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+", help="training checkpoints (runs/.../checkpoints/final.pt)")
    ap.add_argument("--episodes", type=int, default=200, help="deterministic episodes, run at once")
    ap.add_argument("--every", type=int, default=2, help="print every N-th step")
    ap.add_argument("--steps", type=int, default=24, help="print steps below this one")
    ap.add_argument("--seed", type=int, default=0, help="seeds the start states")
    args = ap.parse_args(argv)
    if args.every < 1 or args.steps < 1:
        ap.error("--every and --steps must be >= 1")
    from uav_snn_rl.checkpoint import CheckpointError
    from uav_snn_rl.policy import load_actor

    for path in args.checkpoints:
        try:
            actor, params, _ = load_actor(path)
            prof = flight_profile(actor, params, args.episodes, args.seed)
        except (CheckpointError, ValueError) as exc:
            raise SystemExit(f"error: {exc}") from None
        print_profile(path, params, prof, args.steps, args.every)


def print_profile(path: str, params, prof: dict, steps: int, every: int) -> None:
    """The per-step table below ``steps`` (every ``every``-th step), then the speed and success lines."""
    print(f"{path}  (a_x <= {params.action_bound:g}, v_x <= {params.v_max:g})")
    print("| step | flying | a_x | v_x | std_x |")
    print("|---:|---:|---:|---:|---:|")
    for r in prof["rows"][:steps:every]:
        print(f"| {r['step']} | {r['flying']} | {r['a_x']:.3f} | {r['v_x']:.2f} | {r['std_x']:.2f} |")
    reach = prof["steps_to_95pct_vmax"]
    flight = prof["mean_steps_success"]
    print(
        f"v_x reached {FAST:.0%} of v_max at step {reach:.1f} on average"
        if reach is not None
        else f"v_x never reached {FAST:.0%} of v_max"
    )
    print(
        f"success {prof['success_rate']:.1%}, successful flights "
        + (f"{flight:.1f} steps" if flight is not None else "none")
        + "\n"
    )


if __name__ == "__main__":
    main()
