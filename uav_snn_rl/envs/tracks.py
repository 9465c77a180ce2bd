"""The env's track part: where the planes and openings are (``docs/task.md`` "Layout of an episode").

:class:`PaperTrack` is the paper's fixed layout, from ``env.*`` (``entry_x``, ``corridor_length``,
``window_center_*``) and the episode's opening size: :func:`~uav_snn_rl.envs.dynamics.step`'s own geometry.
:class:`LevelTrack` holds a level's per-row layouts (:mod:`uav_snn_rl.envs.layouts`), drawn per episode from the
level's training or held-out ranges, or a fixed track, and gives the step their geometry hooks.
"""

from __future__ import annotations

import contextlib
from typing import NamedTuple

import torch
from torchrl.data import Bounded, Unbounded

from uav_snn_rl.envs import dynamics, layouts
from uav_snn_rl.envs.observations import feature_scale, level_entries, privileged_count, privileged_features
from uav_snn_rl.envs.refusals import refuse
from uav_snn_rl.envs.tasks import (
    PAPER,
    TaskConfig,
    check_range_set,
    check_track,
    feature_count,
    is_paper,
    level_task,
    task_from,
)


class Starts(NamedTuple):
    """Where the new episodes of some rows start: their opening size ``window`` (``[n, 2]``) and the x of their
    first plane ``entry`` (``[n]``; None: the paper's ``env.entry_x``), for the body's :meth:`start`."""

    window: torch.Tensor
    entry: torch.Tensor | None


class PaperTrack:
    """Three planes at ``entry_x + i * corridor_length``, one w x h opening each at ``window_center_*``, no walls;
    w = h is the episode's window size (the curriculum's). Nothing drawn, nothing stored, nothing to refuse but
    the options that need a layout.

    A track is this interface (:class:`LevelTrack` has the same): ``level``, ``ranges``, ``has_features``,
    ``feature_width``, :meth:`feature_scale`, :meth:`specs`, :meth:`geometry`, :meth:`start_rows`, :meth:`start`,
    :meth:`after_step`, :meth:`set_ranges`, :meth:`set_layout`, :meth:`check_window_size`, :meth:`configure`,
    :meth:`privileged`, :meth:`state` / :meth:`load`."""

    level = None
    layout = fixed = None  # the paper track keeps no per-row layout
    ranges = None  # one fixed layout: no ranges to draw from
    has_features = False  # its observation is the 6-D state (TaskObservationNorm), unless the body adds features
    feature_width = 6  # the target features a body that observes itself reads (dynamics.PaperGeometry)
    replay = None

    def __init__(self, params: dynamics.TaskParams, num_envs: int, device):
        self.params, self.num_envs, self.device = params, num_envs, device
        self.edge_power = 1.0

    def feature_scale(self, params: dynamics.TaskParams) -> torch.Tensor:
        """The 6 target features' scale (the paper's observation: lengths by the box, speeds by v_max)."""
        return torch.tensor([params.box] * 3 + [params.v_max] * 3, dtype=torch.float32)

    def specs(self, batch, device) -> dict:
        planes = self.params.planes
        return {
            "target_x": Bounded(planes[0], planes[-1], shape=(*batch, 1), device=device),
            "passed_windows": Bounded(0, dynamics.NUM_WINDOWS, shape=(*batch, 1), dtype=torch.int64, device=device),
        }

    def configure(self, replay_failed: float, replay_size: int, edge_power: float, privileged: bool) -> None:
        """The options of a drawn layout, refused here: one layout, observed, nothing drawn."""
        if replay_failed:
            refuse("replay_failed", replay_failed, "0 on the paper track (one layout)")
        if float(edge_power) != 1:
            refuse("edge_power", edge_power, "1 on the paper track (nothing is drawn)")
        if privileged:
            refuse("privileged", True, "False on the paper track (its state is observed)")

    def set_ranges(self, name: str) -> None:
        check_range_set(name)  # one fixed layout: its training and held-out ranges are the same

    def set_layout(self, track) -> None:
        if track is not None:
            raise ValueError("a layout needs a level of the task family (task=...); the paper track is fixed")

    def check_window_size(self, size) -> None:
        """Any opening size the box allows (the curriculum's)."""

    def prepare(self, next_window: torch.Tensor, rng: torch.Generator) -> None:
        """Before the first reset: nothing to draw."""

    def geometry(self) -> dynamics.PaperGeometry:
        return dynamics.PAPER_GEOMETRY

    def start_rows(self, mask: torch.Tensor) -> torch.Tensor:
        """The rows whose starts are drawn: every row (the paper's random stream draws one start per row of the
        batch at every reset; the env keeps the masked rows')."""
        return torch.arange(self.num_envs, device=mask.device)

    def start(self, rows: torch.Tensor, next_window: torch.Tensor, rng: torch.Generator) -> Starts:
        return Starts(next_window[rows], None)

    def after_step(self, outputs: dict) -> None:
        """What the track keeps of a step: nothing."""

    def state(self) -> dict | None:
        return None  # nothing to save (the checkpoint keeps no "family" entry)

    def load(self, saved: dict) -> None:
        pass


class LevelGeometry(layouts.LayoutGeometry):
    """A level's geometry hooks (:class:`~uav_snn_rl.envs.layouts.LayoutGeometry`) and its observation: the
    ``target_x`` and ``features`` entries of the running layouts."""

    openings_differ = True  # the next plane's opening may differ from the one just crossed

    def __init__(self, packed: torch.Tensor, level: TaskConfig, walls: bool):
        super().__init__(packed, level.max_openings, level, walls)
        self.level = level

    def observation(self, state: dynamics.TaskState, params: dynamics.TaskParams, noise=None) -> dict:
        return level_entries(state, self, self.level, params, noise)


class LevelTrack:
    """A level's layouts, one per row (``[num_envs]``): ``packed`` (:func:`layouts.pack`) for the running
    episodes, drawn from ``ranges`` (``"train"`` or ``"heldout"``) or, after :meth:`set_layout`, a fixed track."""

    has_features = True

    def __init__(self, level: TaskConfig, params: dynamics.TaskParams, num_envs: int, device):
        self.level, self.params, self.num_envs, self.device = level, params, num_envs, device
        self.nominal = (params.window_center_y, params.window_center_z)  # the curriculum scales offsets from it
        self.fixed: layouts.Layout | None = None
        self.ranges_name = "train"
        self.packed: torch.Tensor | None = None
        self.has_walls = False
        self.replay: FailureReplay | None = None  # set_replay: training episodes replay failed layouts
        self.edge_power = 1.0  # < 1: draws pushed toward the ranges' ends (layouts.toward_edges; the env sets it)
        self.failed = torch.zeros(num_envs, dtype=torch.bool, device=device)  # each row's last episode failed

    @property
    def feature_width(self) -> int:
        return feature_count(self.level)

    def feature_scale(self, params: dynamics.TaskParams) -> torch.Tensor:
        return feature_scale(self.level, params)

    @property
    def ranges(self):
        return getattr(self.level, self.ranges_name)

    def set_ranges(self, name: str) -> None:
        check_range_set(name)
        self.ranges_name = name

    def configure(self, replay_failed: float, replay_size: int, edge_power: float, privileged: bool) -> None:
        """Failure replay (:class:`FailureReplay`); draws toward the ranges' ends and the privileged entry are the
        env's (every level has them)."""
        if replay_failed:
            self.set_replay(replay_failed, replay_size)

    def set_layout(self, track) -> None:
        """Fly a fixed track (the yaml form, checked here) from the next episode on; None: draw again."""
        if track is not None:
            check_track(track, self.level, self.params.box)
        self.fixed = None if track is None else layouts.track_layout(track, self.level, self.num_envs, self.device)

    def prepare(self, next_window: torch.Tensor, rng: torch.Generator) -> None:
        """Before the first reset: layouts in every row (the specs' checks and a fixed track's walls read them),
        then the level's own fixed track (``task.track``) if it has one."""
        self.set_packed(layouts.pack(self.draw(None, next_window, rng)), first=True)
        if self.level.track is not None:
            self.set_layout(self.level.track)

    def check_window_size(self, size) -> None:
        """The curriculum scales drawn layouts, never a fixed track: another size than 20 there is refused."""
        if self.level.track is not None and bool((torch.as_tensor(size) != dynamics.FINAL_WINDOW_SIZE).any()):
            got = float(torch.as_tensor(size).flatten()[0])
            raise ValueError(
                f"window size {got!r} is invalid: must be 20 with task.track (a fixed track is not scaled)"
            )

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

    def geometry(self) -> LevelGeometry:
        return LevelGeometry(self.packed, self.level, self.has_walls)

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

    def start_rows(self, mask: torch.Tensor) -> torch.Tensor:
        """The rows whose starts are drawn: the reset rows only."""
        return mask.nonzero().squeeze(-1)

    def start(self, rows: torch.Tensor, next_window: torch.Tensor, rng: torch.Generator) -> Starts:
        """New layouts for ``rows`` (drawn, or replayed failures), stored; the episodes' first opening size (their
        "window size") and first plane."""
        drawn = self.draw(rows, next_window, rng)
        packed = layouts.pack(drawn)
        if self.replay is not None and self.fixed is None:
            self.replay.push(self.packed[rows[self.failed[rows]]])  # the layouts these rows just failed on
            packed, replayed = self.replay.replace(packed, rng)
            if bool(replayed.any()):
                drawn = layouts.unpack(packed, self.level.max_openings)
        self.set_packed(self.packed.index_copy(0, rows, packed))
        return Starts(drawn.half[:, 0, 0] * 2.0, drawn.planes[:, 0])

    def after_step(self, outputs: dict) -> None:
        """Which rows' episodes just failed (what failure replay stores at their next start)."""
        if self.replay is not None:
            self.failed = (outputs["done"] & ~outputs["success"]).squeeze(-1)

    def privileged_count(self) -> int:
        return privileged_count(self.level)

    def privileged(self, state: dynamics.TaskState, disturbances, params: dynamics.TaskParams) -> torch.Tensor:
        """What an asymmetric critic sees (:func:`~uav_snn_rl.envs.observations.privileged_features`)."""
        d = disturbances
        return privileged_features(state, self.geometry(), self.level, params, d.wind + d.gust, d.delay)

    def state(self) -> dict:
        out = {"layout": self.packed.clone(), "ranges": self.ranges_name}
        if self.replay is not None:
            out["replay"] = self.replay.state()
        return out

    def load(self, saved: dict) -> None:
        self.set_packed(saved["layout"].to(self.device))
        if self.replay is not None and "replay" in saved:
            self.replay.load(saved["replay"])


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


def track_for(task, params: dynamics.TaskParams, num_envs: int, device):
    """The track of ``task`` (None or ``"paper"``: the paper's fixed layout; a level's name, mapping or
    ``TaskConfig``, validated here once, with the ``env.*`` values applied): the one place that tells the tracks
    apart."""
    level = None if task is None or task == PAPER else task_from(task)
    if level is None or is_paper(level):
        return PaperTrack(params, num_envs, device)
    return LevelTrack(level_task(level, params), params, num_envs, device)


@contextlib.contextmanager
def flying(track, layout):
    """Inside the block, ``track`` flies ``layout`` (a level's track, the yaml form, checked by ``set_layout``) in
    the episodes it starts; after it, what it flew before. ``None``: the block changes nothing."""
    if layout is None:
        yield
        return
    fixed = track.fixed
    track.set_layout(layout)
    try:
        yield
    finally:
        track.fixed = fixed
