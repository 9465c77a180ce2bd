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

from uav_snn_rl.envs.tasks import WALL_SIDES, RangesConfig, TaskConfig, stage_rewards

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


class PlaneView(NamedTuple):
    """One plane per row (the target, say): what the step's rules read of it."""

    x: torch.Tensor  # [B]
    center: torch.Tensor  # [B, M, 2]
    half: torch.Tensor  # [B, M, 2]
    ellipse: torch.Tensor  # [B, M] bool
    valid: torch.Tensor  # [B, M] bool
    walls: torch.Tensor  # [B, 4] the corridor into this plane


def pack(layout: Layout) -> torch.Tensor:
    """``[B, K, 1 + 6M + 4]``: each plane's numbers in one row, so a row's plane is one gather."""
    B, K, M, _ = layout.center.shape
    parts = [
        layout.planes.unsqueeze(-1),
        layout.center.reshape(B, K, 2 * M),
        layout.half.reshape(B, K, 2 * M),
        layout.ellipse.to(torch.float32),
        layout.valid.to(torch.float32),
        layout.walls,
    ]
    return torch.cat(parts, dim=-1)


def plane_view(packed: torch.Tensor, target: torch.Tensor, num_openings: int) -> PlaneView:
    """Plane ``target`` (clamped to the last) of each row of a :func:`pack`ed layout."""
    K, M, B = packed.shape[1], num_openings, packed.shape[0]
    row = packed[torch.arange(B, device=packed.device), target.clamp(max=K - 1)]  # [B, F]; faster than gather
    c, h = 1 + 2 * M, 1 + 4 * M
    return PlaneView(
        row[:, 0],
        row[:, 1:c].view(B, M, 2),
        row[:, c:h].view(B, M, 2),
        row[:, h : h + M] > 0.5,
        row[:, h + M : h + 2 * M] > 0.5,
        row[:, h + 2 * M :],
    )


def unpack(packed: torch.Tensor, num_openings: int) -> Layout:
    """The :class:`Layout` of a :func:`pack`ed tensor."""
    B, K, M = packed.shape[0], packed.shape[1], num_openings
    c, h = 1 + 2 * M, 1 + 4 * M
    return Layout(
        packed[..., 0].clone(),
        packed[..., 1:c].reshape(B, K, M, 2).clone(),
        packed[..., c:h].reshape(B, K, M, 2).clone(),
        packed[..., h : h + M] > 0.5,
        packed[..., h + M : h + 2 * M] > 0.5,
        packed[..., h + 2 * M :].clone(),
    )


def view_of(layout: Layout, target: torch.Tensor) -> PlaneView:
    return plane_view(pack(layout), target, layout.center.shape[2])


def nearest_opening(view: PlaneView, y: torch.Tensor, z: torch.Tensor):
    """``(cy, cz, half_w, half_h, ellipse)`` of the plane's opening nearest (y, z) in units of its half sizes,
    |y - cy|/half_w + |z - cz|/half_h (the alignment term's measure); ties: the first. A plane has 1 or 2
    openings (``task.max_openings``), so the pick is one ``where``."""
    center, half, ell = view.center, view.half, view.ellipse
    first = (center[:, 0, 0], center[:, 0, 1], half[:, 0, 0], half[:, 0, 1], ell[:, 0])
    if center.shape[1] == 1:
        return first
    m = (y.unsqueeze(-1) - center[..., 0]).abs() / half[..., 0] + (z.unsqueeze(-1) - center[..., 1]).abs() / half[
        ..., 1
    ]
    second = view.valid[:, 1] & (m[:, 1] < m[:, 0])
    other = (center[:, 1, 0], center[:, 1, 1], half[:, 1, 0], half[:, 1, 1], ell[:, 1])
    return tuple(torch.where(second, b, a) for a, b in zip(first, other))


def inside_any(view: PlaneView, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Is (y, z) inside any opening of the plane: rectangle |dy| <= w/2 and |dz| <= h/2, ellipse
    (dy/(w/2))^2 + (dz/(h/2))^2 <= 1; edges count as inside."""
    dy = (y.unsqueeze(-1) - view.center[..., 0]).abs()
    dz = (z.unsqueeze(-1) - view.center[..., 1]).abs()
    hw, hh = view.half[..., 0], view.half[..., 1]
    rect = (dy <= hw) & (dz <= hh)
    ell = (dy / hw).square() + (dz / hh).square() <= 1.0
    return (view.valid & torch.where(view.ellipse, ell, rect)).any(-1)


def hit_wall(view: PlaneView, target: torch.Tensor, num_planes: int, y: torch.Tensor, z: torch.Tensor):
    """Beyond a wall of the corridor the UAV is in: the one leading into plane ``target`` for 1 <= target < K
    (a UAV that has passed plane k-1 and not yet plane k); a position on the wall itself is allowed."""
    w = view.walls
    beyond = (y > w[:, 0]) | (y < w[:, 1]) | (z > w[:, 2]) | (z < w[:, 3])
    return (target >= 1) & (target < num_planes) & beyond


class LayoutGeometry:
    """The geometry hooks of :func:`uav_snn_rl.envs.dynamics.step` for a batch of :func:`pack`ed layouts
    (torch only). Each target tensor's plane is gathered once and kept (the step asks about the target before
    and after its window logic, the observation about the target and the next plane)."""

    def __init__(self, packed: torch.Tensor, num_openings: int, task: TaskConfig, walls: bool):
        self.packed, self.num_openings, self.walls = packed, num_openings, walls
        self.hit_wall_penalty = float(task.hit_wall_penalty)
        self._rewards = stage_rewards(task)
        self._views: dict = {}

    def view(self, target: torch.Tensor) -> PlaneView:
        if torch.compiler.is_compiling():  # the compiler merges repeated gathers itself; an id() key would guard
            return plane_view(self.packed, target, self.num_openings)
        hit = self._views.get(id(target))
        if hit is None or hit[0] is not target:
            hit = self._views[id(target)] = (target, plane_view(self.packed, target, self.num_openings))
        return hit[1]

    def plane(self, xp, k, target):
        return self.view(target).x

    def num_planes(self, xp, k):
        return self.packed.shape[1]

    def stage_reward(self, xp, k, target):
        return xp.take(self._rewards, target.clamp(max=len(self._rewards) - 1))

    def opening(self, xp, k, state, target, y, z):
        cy, cz, hw, hh, _ = nearest_opening(self.view(target), y, z)
        return cy, cz, hw, hh

    def inside_plane(self, xp, k, state, target, dy, dz, half_w, half_h, y, z):
        return inside_any(self.view(target), y, z)

    def hit_wall(self, state, target, y, z):
        return hit_wall(self.view(target), target, self.packed.shape[1], y, z)


def lateral_demand(layout: Layout) -> torch.Tensor:
    """``[B]`` the sharpest lateral move a layout asks for: over its plane-to-plane transitions, the lateral
    distance (y or z, whichever is larger) from the edge of an opening of plane k to the nearest edge of one of
    plane k + 1 (0 where they overlap), divided by the planes' spacing; the easiest pair of openings counts.
    Held-out layouts fail where this is large (results.md, "Generalisation")."""
    c, h, v = layout.center, layout.half, layout.valid  # [B, K, M, 2], [B, K, M]
    if c.shape[1] < 2:
        return torch.zeros(c.shape[0], device=c.device)
    gap = (c[:, 1:].unsqueeze(2) - c[:, :-1].unsqueeze(3)).abs()  # [B, K-1, M from, M to, 2]
    need = (gap - h[:, 1:].unsqueeze(2) - h[:, :-1].unsqueeze(3)).clamp(min=0).amax(-1)
    pair = v[:, :-1].unsqueeze(3) & v[:, 1:].unsqueeze(2)
    need = torch.where(pair, need, INF).flatten(2).amin(-1)  # [B, K-1]
    spacing = layout.planes[:, 1:] - layout.planes[:, :-1]
    return (need / spacing).amax(-1)


# --------------------------------------------------------------------------------------------- drawing


def sample_layout(
    ranges: RangesConfig,
    task: TaskConfig,
    batch: int,
    gen: torch.Generator,
    device,
    scale: float | torch.Tensor = 1.0,
    nominal: tuple[float, float] = (50.0, 50.0),
    edge_power: float = 1.0,
) -> Layout:
    """``batch`` layouts drawn from ``ranges`` (one uniform draw for all their numbers). ``scale`` >= 1 is the
    curriculum: sizes times ``scale``, centre offsets from ``nominal`` divided by it (1: the level itself).
    ``edge_power`` < 1 pushes each ranged number toward its range's ends (:func:`toward_edges`); the draws of
    the probabilities (shapes, second openings, walls) stay uniform."""
    K, M = task.num_planes, task.max_openings
    if isinstance(scale, torch.Tensor):
        scale = scale.view(-1, 1, 1)  # one curriculum factor per row
    sizes = (1, K - 1, K * M, K * M, K * M, K * M, K * M, K * M, 4 * K)
    u = torch.rand((batch, sum(sizes)), generator=gen, device=device)
    if edge_power != 1.0:  # the ranged numbers are the first 6 groups
        ranged = sum(sizes[:6])
        u = torch.cat([toward_edges(u[:, :ranged], edge_power), u[:, ranged:]], dim=-1)
    u = u.split(sizes, dim=-1)

    def between(lo_hi, x):
        return float(lo_hi[0]) + (float(lo_hi[1]) - float(lo_hi[0])) * x

    entry, gaps = between(ranges.entry_x, u[0]), between(ranges.spacing, u[1])
    planes = torch.cat([entry, entry + gaps.cumsum(-1)], dim=-1)
    grid = lambda x: x.view(batch, K, M)  # noqa: E731
    cy = nominal[0] + (between(ranges.center_y, grid(u[2])) - nominal[0]) / scale
    cz = nominal[1] + (between(ranges.center_z, grid(u[3])) - nominal[1]) / scale
    hw = 0.5 * scale * between(ranges.width, grid(u[4]))
    hh = 0.5 * scale * between(ranges.height, grid(u[5]))
    ellipse = grid(u[6]) < ranges.ellipse_prob
    valid = grid(u[7]) < ranges.second_opening_prob
    valid[..., 0] = True
    sides = u[8].view(batch, K, 4) < ranges.wall_prob
    center, half = torch.stack([cy, cz], -1), torch.stack([hw, hh], -1)
    return Layout(planes, center, half, ellipse, valid, wall_bounds(center, half, valid, sides))


def toward_edges(u: torch.Tensor, power: float) -> torch.Tensor:
    """Uniform draws ``u`` in [0, 1) pushed toward 0 and 1: ``0.5 + 0.5 sign(s) |s|^power`` with ``s = 2u - 1``.
    ``power`` 1 leaves them uniform; below 1 more of them land near a range's ends, none outside it
    (``curriculum.edge_power``: the layouts at the edges of the training ranges are the ones held out ranges
    extend, docs/task.md)."""
    s = 2.0 * u - 1.0
    return 0.5 + 0.5 * s.sign() * s.abs().pow(power)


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


def track_layout(track, task: TaskConfig, batch: int, device="cpu") -> Layout:
    """The same fixed track in every row; ``track`` is validated where it entered (``task_from`` for
    ``task.track``, :func:`~uav_snn_rl.envs.tasks.check_track` for one given to the env or to ``reset``)."""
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
