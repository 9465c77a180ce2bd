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


def feature_scale(task: TaskConfig, params: dynamics.TaskParams) -> torch.Tensor:
    """What :class:`FeatureNorm` divides each feature by (``env.box`` for lengths, ``env.v_max`` for speeds, 1 for
    the shape and for offsets already in units of the opening's half size)."""
    box, v = params.box, params.v_max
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
    cols, dy, dz, hw, hh = _opening_features(view, x, y, z)
    if geo.walls:
        walls = view.walls
        in_corridor = ((state.target >= 1) & (state.target < K)).unsqueeze(-1)
        clear = torch.stack([walls[:, 0] - y, y - walls[:, 1], walls[:, 2] - z, z - walls[:, 3]], -1)
        clear = torch.where(in_corridor & torch.isfinite(clear), clear, box)
    else:  # no wall in any row: every side open
        clear = x.new_full((x.shape[0], 4), box)
    parts = [cols[:, :3], vel, cols[:, 3:], torch.stack([dy / hw, dz / hh], -1), clear]
    if task.observe_next:
        parts.append(_opening_features(geo.view((state.target + 1).clamp(max=K - 1)), x, y, z)[0])
    return torch.cat(parts, dim=-1)


def _opening_features(view: layouts.PlaneView, x, y, z):
    cy, cz, hw, hh, ell = layouts.nearest_opening(view, y, z)
    dy, dz = y - cy, z - cz
    return torch.stack([view.x - x, dy, dz, 2.0 * hw, 2.0 * hh, ell.to(torch.float32)], -1), dy, dz, hw, hh
