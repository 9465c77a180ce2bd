"""Per-episode layouts of the task family, as batched tensors: planes, openings, corridor walls.

A :class:`Layout` holds one track per row of the batch. :class:`LayoutGeometry` gives
:func:`uav_snn_rl.envs.dynamics.step` the four geometry hooks it asks the paper task for (target plane,
nearest opening, inside test, walls), so the step itself -- its order of terms, every reward -- is written
once. Layouts are drawn from a :class:`~uav_snn_rl.envs.tasks.RangesConfig` (:func:`sample_layout`) or read
from a fixed track (:func:`track_layout`); ``docs/task.md`` states the rules.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from uav_snn_rl.envs.tasks import WALL_SIDES, RangesConfig, TaskConfig, check_track, stage_rewards

INF = float("inf")


class Layout(NamedTuple):
    """``B`` tracks of ``K`` planes with up to ``M`` openings each."""

    planes: torch.Tensor  # [B, K] x of each plane, increasing
    center: torch.Tensor  # [B, K, M, 2] (y, z) of each opening's centre
    half: torch.Tensor  # [B, K, M, 2] half width, half height
    ellipse: torch.Tensor  # [B, K, M] bool: an ellipse inscribed in the w x h rectangle (else the rectangle)
    valid: torch.Tensor  # [B, K, M] bool: the opening exists (opening 0 always does)
    walls: torch.Tensor  # [B, K, 4] bounds of the corridor leading INTO plane k: y_max (left), y_min (right),
    #                      z_max (top), z_min (bottom); +-inf where that side is open; row 0 is always open


def merge(mask: torch.Tensor, new: Layout, old: Layout) -> Layout:
    """Rows where ``mask`` is set from ``new``, the others from ``old``."""
    return Layout(*(torch.where(mask.view(-1, *([1] * (o.ndim - 1))), n, o) for n, o in zip(new, old)))


def _gather_plane(t: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``t[b, index[b]]`` for a ``[B, K, ...]`` tensor."""
    idx = index.view(-1, *([1] * (t.ndim - 1))).expand(-1, 1, *t.shape[2:])
    return t.gather(1, idx).squeeze(1)


def nearest_opening(layout: Layout, target: torch.Tensor, y: torch.Tensor, z: torch.Tensor):
    """``(cy, cz, half_w, half_h, ellipse)`` of the opening of plane ``target`` (clamped to the last) that is
    nearest (y, z) in units of its half sizes, |y - cy|/half_w + |z - cz|/half_h (the alignment term's measure)."""
    k = target.clamp(max=layout.planes.shape[1] - 1)
    center, half = _gather_plane(layout.center, k), _gather_plane(layout.half, k)  # [B, M, 2]
    valid, ellipse = _gather_plane(layout.valid, k), _gather_plane(layout.ellipse, k)  # [B, M]
    misalign = (y.unsqueeze(-1) - center[..., 0]).abs() / half[..., 0] + (
        z.unsqueeze(-1) - center[..., 1]
    ).abs() / half[..., 1]
    j = torch.where(valid, misalign, INF).argmin(-1, keepdim=True)  # ties: the first
    pick = lambda t: t.gather(1, j).squeeze(1)  # noqa: E731
    return pick(center[..., 0]), pick(center[..., 1]), pick(half[..., 0]), pick(half[..., 1]), pick(ellipse)


def inside_any(layout: Layout, target: torch.Tensor, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Is (y, z) inside any opening of plane ``target``: rectangle |dy| <= w/2 and |dz| <= h/2, ellipse
    (dy/(w/2))^2 + (dz/(h/2))^2 <= 1; edges count as inside."""
    k = target.clamp(max=layout.planes.shape[1] - 1)
    center, half = _gather_plane(layout.center, k), _gather_plane(layout.half, k)
    valid, ellipse = _gather_plane(layout.valid, k), _gather_plane(layout.ellipse, k)
    dy = (y.unsqueeze(-1) - center[..., 0]).abs()
    dz = (z.unsqueeze(-1) - center[..., 1]).abs()
    rect = (dy <= half[..., 0]) & (dz <= half[..., 1])
    ell = (dy / half[..., 0]).square() + (dz / half[..., 1]).square() <= 1.0
    return (valid & torch.where(ellipse, ell, rect)).any(-1)


def hit_wall(layout: Layout, target: torch.Tensor, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Beyond a wall of the corridor the UAV is in: the one leading into plane ``target`` for 1 <= target < K
    (a UAV that has passed plane k-1 and not yet plane k); a position on the wall itself is allowed."""
    K = layout.planes.shape[1]
    inside_corridor = (target >= 1) & (target < K)
    w = _gather_plane(layout.walls, target.clamp(max=K - 1))  # [B, 4]
    beyond = (y > w[:, 0]) | (y < w[:, 1]) | (z > w[:, 2]) | (z < w[:, 3])
    return inside_corridor & beyond


class LayoutGeometry:
    """The geometry hooks of :func:`uav_snn_rl.envs.dynamics.step` for a batch of layouts (torch only)."""

    def __init__(self, layout: Layout, task: TaskConfig):
        self.layout, self.walls = layout, bool(torch.isfinite(layout.walls).any())
        self.hit_wall_penalty = float(task.hit_wall_penalty)
        self._rewards = stage_rewards(task)

    def plane(self, xp, k, target):
        return _gather_plane(self.layout.planes, target.clamp(max=self.layout.planes.shape[1] - 1))

    def num_planes(self, xp, k):
        return self.layout.planes.shape[1]

    def stage_reward(self, xp, k, target):
        return xp.take(self._rewards, target.clamp(max=len(self._rewards) - 1))

    def opening(self, xp, k, state, target, y, z):
        cy, cz, hw, hh, _ = nearest_opening(self.layout, target, y, z)
        return cy, cz, hw, hh

    def inside_plane(self, xp, k, state, target, dy, dz, half_w, half_h, y, z):
        return inside_any(self.layout, target, y, z)

    def hit_wall(self, state, target, y, z):
        return hit_wall(self.layout, target, y, z)


# --------------------------------------------------------------------------------------------- drawing


def _uniform(lo_hi, shape, gen, device) -> torch.Tensor:
    lo, hi = float(lo_hi[0]), float(lo_hi[1])
    u = torch.rand(shape, generator=gen, device=device)
    return lo + (hi - lo) * u


def sample_layout(
    ranges: RangesConfig,
    task: TaskConfig,
    batch: int,
    gen: torch.Generator,
    device,
    scale: float | torch.Tensor = 1.0,
    nominal: tuple[float, float] = (50.0, 50.0),
) -> Layout:
    """``batch`` layouts drawn from ``ranges``. ``scale`` >= 1 is the curriculum: sizes times ``scale``, centre
    offsets from ``nominal`` divided by it (``scale`` = 1 is the level itself)."""
    K, M = task.num_planes, task.max_openings
    if isinstance(scale, torch.Tensor):
        scale = scale.view(-1, 1, 1)  # one curriculum factor per row
    entry = _uniform(ranges.entry_x, (batch, 1), gen, device)
    gaps = _uniform(ranges.spacing, (batch, K - 1), gen, device)
    planes = torch.cat([entry, entry + gaps.cumsum(-1)], dim=-1)
    cy = nominal[0] + (_uniform(ranges.center_y, (batch, K, M), gen, device) - nominal[0]) / scale
    cz = nominal[1] + (_uniform(ranges.center_z, (batch, K, M), gen, device) - nominal[1]) / scale
    hw = 0.5 * scale * _uniform(ranges.width, (batch, K, M), gen, device)
    hh = 0.5 * scale * _uniform(ranges.height, (batch, K, M), gen, device)
    ellipse = torch.rand((batch, K, M), generator=gen, device=device) < ranges.ellipse_prob
    valid = torch.rand((batch, K, M), generator=gen, device=device) < ranges.second_opening_prob
    valid[..., 0] = True
    sides = torch.rand((batch, K, 4), generator=gen, device=device) < ranges.wall_prob
    center, half = torch.stack([cy, cz], -1), torch.stack([hw, hh], -1)
    return Layout(planes, center, half, ellipse, valid, wall_bounds(center, half, valid, sides))


def wall_bounds(center, half, valid, sides) -> torch.Tensor:
    """``[B, K, 4]`` wall positions from per-corridor side flags ``sides`` ([B, K, 4] bool, row 0 ignored).
    A wall is the extrusion of the openings' edge on its side: it lies at the outermost edge, on that side,
    of the openings of the two planes it joins (so a UAV that passed the first can always reach the second)."""
    lo_edge, hi_edge = center - half, center + half  # [B, K, M, 2]
    hi = torch.where(valid.unsqueeze(-1), hi_edge, -INF).amax(2)  # [B, K, 2] per plane, over its openings
    lo = torch.where(valid.unsqueeze(-1), lo_edge, INF).amin(2)
    hi2 = torch.maximum(hi[:, 1:], hi[:, :-1])  # corridor into plane k: planes k-1 and k
    lo2 = torch.minimum(lo[:, 1:], lo[:, :-1])
    bounds = torch.stack([hi2[..., 0], lo2[..., 0], hi2[..., 1], lo2[..., 1]], -1)  # left, right, top, bottom
    open_ = torch.tensor([INF, -INF, INF, -INF], device=center.device)
    bounds = torch.where(sides[:, 1:], bounds, open_)
    return torch.cat([open_.expand(bounds.shape[0], 1, 4), bounds], dim=1)


# ------------------------------------------------------------------------------------ fixed tracks


def track_layout(track, task: TaskConfig, batch: int, device="cpu", box: float = 100.0) -> Layout:
    """The same fixed track in every row (checked first, :func:`check_track`)."""
    check_track(track, task, box)
    K, M = task.num_planes, task.max_openings
    planes = torch.zeros(K)
    center, half = torch.full((K, M, 2), 50.0), torch.ones(K, M, 2)
    ellipse, valid = torch.zeros(K, M, dtype=torch.bool), torch.zeros(K, M, dtype=torch.bool)
    sides = torch.zeros(K, 4, dtype=torch.bool)
    for i, plane in enumerate(track):
        planes[i] = float(plane["x"])
        for j, o in enumerate(plane["openings"]):
            center[i, j] = torch.tensor([float(o["y"]), float(o["z"])])
            half[i, j] = torch.tensor([0.5 * float(o["w"]), 0.5 * float(o["h"])])
            ellipse[i, j] = o.get("shape", "rectangle") == "ellipse"
            valid[i, j] = True
        for side in plane.get("walls") or []:
            sides[i, WALL_SIDES.index(side)] = True
    one = lambda t: t.unsqueeze(0).expand(batch, *t.shape).clone().to(device)  # noqa: E731
    center, half, valid = one(center), one(half), one(valid)
    return Layout(one(planes), center, half, one(ellipse), valid, wall_bounds(center, half, valid, one(sides)))


def layout_as_track(layout: Layout, row: int = 0) -> list[dict]:
    """One row of a layout as a fixed track (the yaml/``reset(options={"layout": ...})`` form)."""
    out = []
    walls = layout.walls[row]
    for i in range(layout.planes.shape[1]):
        openings = []
        for j in range(layout.center.shape[2]):
            if bool(layout.valid[row, i, j]):
                c, h = layout.center[row, i, j].tolist(), layout.half[row, i, j].tolist()
                shape = "ellipse" if bool(layout.ellipse[row, i, j]) else "rectangle"
                openings.append({"y": c[0], "z": c[1], "w": 2 * h[0], "h": 2 * h[1], "shape": shape})
        sides = [s for s, v in zip(WALL_SIDES, walls[i].tolist()) if math.isfinite(v)]
        out.append({"x": float(layout.planes[row, i]), "openings": openings, **({"walls": sides} if sides else {})})
    return out
