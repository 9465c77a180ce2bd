"""The env's observation part: what the agent observes of a level (``docs/task.md`` "What the agent observes").

The paper track's observation is its 6-D state (:func:`~uav_snn_rl.envs.dynamics.observation_from_raw`,
written by :class:`~uav_snn_rl.envs.transforms.TaskObservationNorm`); a level's env writes ``features`` in
physical units (:func:`task_features`, noisy when the level adds sensor noise) and
:class:`~uav_snn_rl.envs.transforms.FeatureNorm` divides them by :func:`feature_scale`.
"""

from __future__ import annotations

import torch

from uav_snn_rl.envs import dynamics, layouts
from uav_snn_rl.envs.tasks import TaskConfig

CRITIC_OBSERVATION = "critic_observation"  # an asymmetric critic's input: the observation, then ``privileged``

# relative features: time to go is counted at no less than this fraction of v_max (a UAV at rest in front of a
# plane is far from it in time, not infinitely far), in at least one step and at most _MAX_STEPS
_MIN_SPEED_FRACTION = 0.1
_MAX_STEPS = 40.0
_STEPS_SCALE = 40.0  # steps to go are divided by this (their cap: 1 reads "40 steps or more")
_MAX_REQUIRED_SPEED = 2.0  # the lateral speed that reaches the opening's centre, at most this x v_max
_OPEN_SIDE = 3.0  # clearances are capped at 3 half sizes (an open side reads 3) and divided by 3
# Every relative feature stays O(1) after its scale: inputs of 5 (the clip) on many features at once saturated
# the first spiking layer and held the policy's std at its cap (a run with them never learned).


def feature_scale(task: TaskConfig, params: dynamics.TaskParams) -> torch.Tensor:
    """What :class:`FeatureNorm` divides each feature by (``env.box`` for lengths, ``env.v_max`` for speeds, 1 for
    the shape and for offsets already in units of the opening's half size)."""
    box, v = params.box, params.v_max
    if task.observation == "relative":
        half = 0.5 * box  # half sizes / (box / 2) = sizes / box, as the absolute features' w, h
        side = _OPEN_SIDE
        scale = [box, _STEPS_SCALE, 1.0, 1.0, v, v, v, v, v, half, half, 1.0, side, side, side, side]
        if task.observe_next:
            scale += [_STEPS_SCALE, 1.0, 1.0, v, v, half, half, 1.0]
        return torch.tensor(scale, dtype=torch.float32)
    scale = [box] * 3 + [v] * 3 + [box, box, 1.0, 1.0, 1.0] + [box] * 4
    if task.observe_next:
        scale += [box] * 5 + [1.0]
    return torch.tensor(scale, dtype=torch.float32)


def level_entries(state: dynamics.TaskState, geo: layouts.LayoutGeometry, task: TaskConfig, params, noise=None) -> dict:
    """A level's observation entries besides the paper track's: its ``target_x`` and its ``features``."""
    return {
        "target_x": geo.plane(None, None, state.target).unsqueeze(-1),
        "features": task_features(state, geo, task, params, noise),
    }


def task_features(
    state: dynamics.TaskState, geo: layouts.LayoutGeometry, task: TaskConfig, params: dynamics.TaskParams, noise=None
):
    """The agent's observation in physical units, ``[B, 15]`` (``[B, 21]`` with ``observe_next``):
    ``[xt - x, y - cy, z - cz, vx, vy, vz, w, h, ellipse, (y - cy)/(w/2), (z - cz)/(h/2), left, right, top,
    bottom (, next plane's x - x, y - cy, z - cz, w, h, ellipse)]``: the target plane's opening nearest the
    UAV, the offset in units of its half size (what decides a pass), the clearance to each wall of the
    corridor the UAV is in (the box size where that side is open). ``noise`` ([B, 6], the sensor noise) is
    added to the observed position and velocity only."""
    pos, vel = state.pos, state.vel
    if noise is not None:
        pos, vel = pos + noise[:, :3], vel + noise[:, 3:]
    x, y, z = pos.unbind(-1)
    K, box = geo.num_planes(None, None), params.box
    view = geo.view(state.target)
    if task.observation == "relative":
        return relative_features(state, geo, task, params, x, y, z, vel)
    cols, dy, dz, hw, hh = _opening_features(view, x, y, z)
    clear = _clearances(state, geo, view, y, z, box)
    parts = [cols[:, :3], vel, cols[:, 3:], torch.stack([dy / hw, dz / hh], -1), clear]
    if task.observe_next:
        parts.append(_opening_features(geo.view((state.target + 1).clamp(max=K - 1)), x, y, z)[0])
    return torch.cat(parts, dim=-1)


def _clearances(state, geo, view: layouts.PlaneView, y, z, open_value):
    """``[B, 4]`` clearance to the left, right, top and bottom wall of the corridor the UAV is in (``open_value``
    where that side is open, or before the first plane / after the last)."""
    K = geo.num_planes(None, None)
    if not geo.walls:  # no wall in any row: every side open
        return y.new_full((y.shape[0], 4), open_value)
    walls = view.walls
    in_corridor = ((state.target >= 1) & (state.target < K)).unsqueeze(-1)
    clear = torch.stack([walls[:, 0] - y, y - walls[:, 1], walls[:, 2] - z, z - walls[:, 3]], -1)
    return torch.where(in_corridor & torch.isfinite(clear), clear, open_value)


def relative_features(state, geo: layouts.LayoutGeometry, task: TaskConfig, params, x, y, z, vel):
    """``task.observation=relative`` (docs/task.md): every geometric feature relative to the target opening and
    normalised by its size or by the current speed, so that a wider layout range is an interpolation in them.

    ``[xt - x, steps to xt, (y - cy)/hw, (z - cz)/hh, vx, vy, vz, (cy - y)/t, (cz - z)/t, hw, hh, e, the four
    clearances / hw or hh (, steps from xt to the next plane, (y - cy')/hw', (z - cz')/hh', (cy' - cy)/t',
    (cz' - cz)/t', hw', hh', e')]`` with t = steps to go x dt (the lateral speed that reaches the opening's centre
    at the plane, at most 2 v_max), primes for the next plane; steps are counted at max(vx, 0.1 v_max), at least 1
    and at most 40; clearances are capped at 3 half sizes (an open side reads 3)."""
    K, dt = geo.num_planes(None, None), params.dt
    view = geo.view(state.target)
    cy, cz, hw, hh, ell = layouts.nearest_opening(view, y, z)
    vx = vel[:, 0]
    per_step = vx.clamp(min=_MIN_SPEED_FRACTION * params.v_max) * dt  # distance flown in one step
    dx = view.x - x
    steps = (dx / per_step).clamp(max=_MAX_STEPS)
    t = steps.clamp(min=1.0) * dt
    clear = _clearances(state, geo, view, y, z, float("inf")) / torch.stack([hw, hw, hh, hh], -1)
    top = _MAX_REQUIRED_SPEED * params.v_max
    cols = [dx, steps, (y - cy) / hw, (z - cz) / hh, vel[:, 0], vel[:, 1], vel[:, 2]]
    cols += [((cy - y) / t).clamp(-top, top), ((cz - z) / t).clamp(-top, top)]
    cols += [hw, hh, ell.to(torch.float32)]
    out = [torch.stack(cols, -1), clear.clamp(max=_OPEN_SIDE)]
    if task.observe_next:
        after = geo.view((state.target + 1).clamp(max=K - 1))
        ny, nz, nhw, nhh, nell = layouts.nearest_opening(after, y, z)
        gap = ((after.x - view.x) / per_step).clamp(max=_MAX_STEPS)
        tn = gap.clamp(min=1.0) * dt
        cols = [
            gap,
            (y - ny) / nhw,
            (z - nz) / nhh,
            ((ny - cy) / tn).clamp(-top, top),
            ((nz - cz) / tn).clamp(-top, top),
        ]
        cols += [nhw, nhh, nell.to(torch.float32)]
        out.append(torch.stack(cols, -1))
    return torch.cat(out, dim=-1)


def _opening_features(view: layouts.PlaneView, x, y, z):
    cy, cz, hw, hh, ell = layouts.nearest_opening(view, y, z)
    dy, dz = y - cy, z - cz
    return torch.stack([view.x - x, dy, dz, 2.0 * hw, 2.0 * hh, ell.to(torch.float32)], -1), dy, dz, hw, hh


# Feature indices of the y- and z-like quantities per observation, and the wall pairs each mirror swaps:
# ``(negated, swapped)``. Mirroring y about the box's centre line flips every y offset, y speed and y rate, and
# exchanges the left and right walls (z likewise, top and bottom); sizes, x and shapes are unchanged.
_MIRRORED = {
    ("absolute", "y"): ((1, 4, 9, 16), (11, 12)),
    ("absolute", "z"): ((2, 5, 10, 17), (13, 14)),
    ("relative", "y"): ((2, 5, 7, 17, 19), (12, 13)),
    ("relative", "z"): ((3, 6, 8, 18, 20), (14, 15)),
}
MIRROR_AXES = ("y", "z")


def feature_mirror(task: TaskConfig, axis: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``(sign, index)`` with ``mirrored = features[..., index] * sign``: the level's observation of the layout
    mirrored in ``axis`` (y -> 2 cy0 - y about the nominal centre; the level's ranges, start, walls, wind and noise
    are symmetric about it). The action mirrors by negating its ``axis`` component."""
    if axis not in MIRROR_AXES:
        raise ValueError(f"mirror axis must be one of {', '.join(MIRROR_AXES)}, got {axis!r}")
    from uav_snn_rl.envs.tasks import feature_count

    n = feature_count(task)
    negated, (a, b) = _MIRRORED[(task.observation, axis)]
    sign = torch.ones(n)
    sign[[i for i in negated if i < n]] = -1.0
    index = torch.arange(n)
    index[a], index[b] = b, a
    return sign, index


def privileged_count(task: TaskConfig) -> int:
    """Width of a level's ``privileged`` entry (:func:`privileged_features`)."""
    from uav_snn_rl.envs.tasks import feature_count

    return feature_count(task) + task.num_planes * (1 + 6 * task.max_openings) + 3 + 1


def privileged_features(state: dynamics.TaskState, geo: layouts.LayoutGeometry, task: TaskConfig, params, wind, delay):
    """What an asymmetric critic sees of a level (issue 26, lever 3), normalised to [-5, 5]: the agent's features
    of the *true* state (no sensor noise), every plane's openings relative to the UAV (x, y, z offsets / box,
    half sizes / 10, present) and whether it is passed, the wind + gust acceleration / action bound and the delay
    / its maximum. The actor never reads it."""
    from uav_snn_rl.envs.tasks import MAX_DELAY

    true = dynamics.normalize_features(task_features(state, geo, task, params), feature_scale(task, params))
    packed, M = geo.packed, task.max_openings
    B, K = packed.shape[0], packed.shape[1]
    c, h = 1 + 2 * M, 1 + 4 * M
    pos = state.pos
    planes = packed[..., 0]
    center, half = packed[..., 1:c].view(B, K, M, 2), packed[..., c:h].view(B, K, M, 2)
    valid = packed[..., h + M : h + 2 * M]
    offset = (center - pos[:, None, None, 1:]) / params.box
    ahead = ((planes - pos[:, :1]) / params.box).unsqueeze(-1).expand(B, K, M)
    openings = torch.cat([ahead.unsqueeze(-1), offset, half / (0.5 * dynamics.FINAL_WINDOW_SIZE), valid[..., None]], -1)
    passed = (torch.arange(K, device=pos.device) < state.target.unsqueeze(-1)).to(torch.float32)
    parts = [true, passed, openings.reshape(B, K * M * 6), wind / params.action_bound]
    parts.append((delay.to(torch.float32) / MAX_DELAY).unsqueeze(-1))
    return torch.cat(parts, -1).nan_to_num(nan=0.0, posinf=0.0, neginf=0.0).clamp(-5.0, 5.0)
