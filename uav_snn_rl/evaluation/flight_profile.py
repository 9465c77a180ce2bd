"""How hard a trained policy flies: the deterministic policy's thrust and speed along x, step by step.

For a policy, runs ``episodes`` deterministic episodes at 20x20 (all at once, one batched env) and gives, at
every step, the mean over the episodes still flying of: the x-acceleration the env receives (``a_x``, at most
``env.action_bound``), the x-speed before that step (``v_x``, at most ``env.v_max``), and the policy's
exploration std on x (what a sample would add); then the mean step at which ``v_x`` first reached 95% of
``v_max`` and the mean successful flight length. It shows where a slow flight loses time: too little thrust
while accelerating, or cruising below the speed limit (``uav-snn-aggregate --flight-profile CHECKPOINT``).
"""

from __future__ import annotations

from uav_snn_rl.envs.refusals import require
from uav_snn_rl.envs.spec import DEFAULT_BODY

FAST = 0.95  # "fast": v_x at this fraction of v_max


def flight_profile(actor, spec, episodes: int = 200, seed: int = 0, window_size: float = 20.0) -> dict:
    """Per-step means (over episodes still flying) of a_x, v_x and the x std; the step v_x first reached FAST of
    v_max (episodes that never did are left out) and the successful episodes' mean length. ``spec``: the env
    flown (an :class:`~uav_snn_rl.envs.EnvSpec`, a checkpoint's: its level, body and physics; its range set).
    a_x is the point mass's commanded acceleration; for another body (whose action is no acceleration) the
    x-acceleration it reached, the change of v_x over the step."""
    import torch
    from tensordict.nn import InteractionType, set_interaction_type
    from torchrl.envs.utils import step_mdp

    require(episodes >= 1, "episodes", episodes, ">= 1")
    params, commanded = spec.params, spec.body == DEFAULT_BODY
    env = spec.evaluation().make_env(episodes, seed=seed, window_size=window_size)
    active = torch.ones(episodes, dtype=torch.bool)
    reached = torch.full((episodes,), -1, dtype=torch.long)
    rows, lengths, success = [], torch.zeros(episodes), torch.zeros(episodes, dtype=torch.bool)
    td = env.reset()
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        for step in range(params.max_steps):
            td = actor(td)
            vx = td["state"][:, 3]
            fast = (vx >= FAST * params.v_max) & (reached < 0) & active
            reached[fast] = step
            ax = params.action_bound * torch.tanh(td["action"][:, 0]) if commanded else None
            row = {"step": step, "flying": int(active.sum()), "a_x": None, "v_x": float(vx[active].mean())}
            row["std_x"] = float(td["scale"][active, 0].mean())
            td = env.step(td)
            ax = (td["next", "state"][:, 3] - vx) / params.dt if ax is None else ax
            row["a_x"] = float(ax[active].mean())
            rows.append({k: row[k] for k in ("step", "flying", "a_x", "v_x", "std_x")})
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
