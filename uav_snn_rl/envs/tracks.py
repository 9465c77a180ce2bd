"""The env's track part: where the planes and openings are (``docs/task.md`` "Layout of an episode").

:class:`PaperTrack` is the paper's fixed layout, from ``env.*`` (``entry_x``, ``corridor_length``,
``window_center_*``) and the episode's opening size: :func:`~uav_snn_rl.envs.dynamics.step`'s own geometry.
:class:`LevelTrack` holds a level's per-row layouts (:mod:`uav_snn_rl.envs.layouts`), drawn per episode from the
level's training or held-out ranges, or a fixed track, and gives the step their geometry hooks.
"""

from __future__ import annotations

import torch
from torchrl.data import Bounded, Unbounded

from uav_snn_rl.envs import dynamics, layouts
from uav_snn_rl.envs.tasks import TaskConfig, check_range_set


class PaperTrack:
    """Three planes at ``entry_x + i * corridor_length``, one w x h opening each at ``window_center_*``, no walls;
    w = h is the episode's window size (the curriculum's). Nothing drawn, nothing stored."""

    level = None
    layout = None  # the paper track keeps no per-row layout

    def __init__(self, params: dynamics.TaskParams):
        self.params = params

    def specs(self, batch, device) -> dict:
        planes = self.params.planes
        return {
            "target_x": Bounded(planes[0], planes[-1], shape=(*batch, 1), device=device),
            "passed_windows": Bounded(0, dynamics.NUM_WINDOWS, shape=(*batch, 1), dtype=torch.int64, device=device),
        }

    def set_ranges(self, name: str) -> None:
        check_range_set(name)  # one fixed layout: its training and held-out ranges are the same

    def geometry(self):
        return None  # the step's own (dynamics._PaperGeometry)


class LevelTrack:
    """A level's layouts, one per row (``[num_envs]``): ``packed`` (:func:`layouts.pack`) for the running
    episodes, drawn from ``ranges`` (``"train"`` or ``"heldout"``) or, after :meth:`set_layout`, a fixed track."""

    def __init__(self, level: TaskConfig, params: dynamics.TaskParams, num_envs: int, device):
        self.level, self.num_envs, self.device = level, num_envs, device
        self.nominal = (params.window_center_y, params.window_center_z)  # the curriculum scales offsets from it
        self.fixed: layouts.Layout | None = None
        self.ranges_name = "train"
        self.packed: torch.Tensor | None = None
        self.has_walls = False
        self.replay: FailureReplay | None = None  # set_replay: training episodes replay failed layouts
        self.edge_power = 1.0  # < 1: draws pushed toward the ranges' ends (layouts.toward_edges; the env sets it)

    @property
    def ranges(self):
        return getattr(self.level, self.ranges_name)

    def set_ranges(self, name: str) -> None:
        check_range_set(name)
        self.ranges_name = name

    def set_layout(self, track) -> None:
        """Fly a fixed track (validated where it entered) from the next episode on; None: draw again."""
        self.fixed = None if track is None else layouts.track_layout(track, self.level, self.num_envs, self.device)

    @property
    def layout(self) -> layouts.Layout:
        """The running episodes' layouts (a copy)."""
        return layouts.unpack(self.packed, self.level.max_openings)

    def specs(self, batch, device) -> dict:
        K = self.level.num_planes
        return {
            "target_x": Unbounded(shape=(*batch, 1), device=device),
            "passed_windows": Bounded(0, K, shape=(*batch, 1), dtype=torch.int64, device=device),
        }

    def set_packed(self, packed: torch.Tensor, first: bool = False) -> None:
        self.packed = packed
        if first or self.fixed is not None or self.ranges.wall_prob > 0:
            self.has_walls = bool(torch.isfinite(packed[..., -4:]).any())  # a sync: only where walls can be
        # else: drawn from ranges without walls; the running episodes keep theirs until they end

    def geometry(self) -> layouts.LayoutGeometry:
        return layouts.LayoutGeometry(self.packed, self.level.max_openings, self.level, self.has_walls)

    def set_replay(self, probability: float, size: int) -> None:
        """From now on a new episode flies, with ``probability``, one of the last ``size`` layouts an episode
        failed on (0: off); the layouts were drawn from the same ranges, so nothing outside them is flown."""
        self.replay = FailureReplay(probability, size, self.device) if probability > 0 else None

    def draw(self, rows: torch.Tensor | None, next_window: torch.Tensor, rng: torch.Generator) -> layouts.Layout:
        """Layouts for the next episodes of ``rows`` (indices; None: every row); the curriculum's size ``s``
        (``next_window``) scales a drawn layout (sizes x s/20, centre offsets / (s/20)), never a fixed track."""
        if self.fixed is not None:
            return self.fixed if rows is None else layouts.Layout(*(t[rows] for t in self.fixed))
        size = next_window[:, 0] if rows is None else next_window[rows, 0]
        scale = (size / dynamics.FINAL_WINDOW_SIZE).clamp(min=1e-6)
        n = int(size.shape[0])
        return layouts.sample_layout(self.ranges, self.level, n, rng, self.device, scale, self.nominal, self.edge_power)

    def state(self) -> dict:
        out = {"layout": self.packed.clone(), "ranges": self.ranges_name}
        if self.replay is not None:
            out["replay"] = self.replay.state()
        return out


class FailureReplay:
    """Where the policy fails, train more (issue 26, lever 4): a ring of the packed layouts of episodes that
    ended without success, and the draw that hands them to new episodes (prioritised level replay with a
    binary score, Jiang et al. 2021). Only layouts of the ranges the env drew from enter it."""

    def __init__(self, probability: float, size: int, device):
        if not 0 < probability <= 1 or int(size) < 1:
            raise ValueError(f"replay needs a probability in (0, 1] and a size >= 1, got {probability!r}, {size!r}")
        self.probability, self.size, self.device = float(probability), int(size), device
        self.store: torch.Tensor | None = None  # [size, K, F] packed layouts
        self.count = 0  # layouts written so far (the ring's next slot is count % size)

    def push(self, packed: torch.Tensor) -> None:
        n = int(packed.shape[0])
        if n == 0:
            return
        if self.store is None:
            self.store = packed.new_zeros((self.size, *packed.shape[1:]))
        packed = packed[-self.size :]
        slots = (self.count + torch.arange(packed.shape[0], device=packed.device)) % self.size
        self.store[slots] = packed
        self.count += n

    def replace(self, packed: torch.Tensor, rng: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """``packed`` (the fresh draws of the reset rows) with some rows replaced by stored failures; and the
        mask of replaced rows."""
        n = int(packed.shape[0])
        if self.count == 0 or n == 0:
            return packed, torch.zeros(n, dtype=torch.bool, device=packed.device)
        take = torch.rand(n, generator=rng, device=packed.device) < self.probability
        pick = torch.randint(0, min(self.count, self.size), (n,), generator=rng, device=packed.device)
        return torch.where(take.view(-1, 1, 1), self.store[pick], packed), take

    def state(self) -> dict:
        return {"store": None if self.store is None else self.store.clone(), "count": self.count}

    def load(self, saved: dict) -> None:
        self.store = None if saved["store"] is None else saved["store"].to(self.device)
        self.count = int(saved["count"])
