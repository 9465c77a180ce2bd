"""The task family's settings (``task=`` in Hydra): layout ranges for training and held-out evaluation,
corridor walls, disturbances, a fixed track, and what the agent observes. ``docs/task.md`` states the rules.

``paper`` (the default) is the paper's task itself and runs the paper env unchanged; every other level runs
:class:`~uav_snn_rl.envs.torchrl_env.UAVWindowEnv` with a level's track. Every check here runs before any work and
names the key; :func:`task_from` is where a level enters.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, List, Optional

from uav_snn_rl.envs.dynamics import NUM_WINDOWS, TaskParams
from uav_snn_rl.envs.refusals import refuse

MAX_PLANES = 8
MAX_DELAY = 8
SHAPES = ("rectangle", "ellipse")
WALL_SIDES = ("left", "right", "top", "bottom")  # left = +y, right = -y (x forward, z up), top = +z, bottom = -z
RANGE_SETS = ("train", "heldout")
PAPER = "paper"
# what a level's agent observes (docs/task.md "What the agent observes"): "absolute" lengths in units of the box;
# "relative" every geometric feature in units of the target opening's half size or of steps at the current speed
OBSERVATIONS = ("absolute", "relative")


def _pair(lo: float, hi: float):
    return field(default_factory=lambda: [float(lo), float(hi)])


@dataclass
class RangesConfig:
    """One set of ranges a layout and its disturbances are drawn from (uniform in [lo, hi], per episode)."""

    entry_x: List[float] = _pair(60, 60)  # x of the first plane
    spacing: List[float] = _pair(10, 10)  # x distance between consecutive planes (drawn per gap)
    center_y: List[float] = _pair(50, 50)  # y of an opening's centre
    center_z: List[float] = _pair(50, 50)  # z of an opening's centre
    width: List[float] = _pair(20, 20)  # y-extent w of an opening
    height: List[float] = _pair(20, 20)  # z-extent h of an opening
    ellipse_prob: float = 0.0  # probability that an opening is an ellipse inscribed in w x h (else a rectangle)
    second_opening_prob: float = 0.0  # probability that a plane has a second opening (drawn from the same ranges)
    wall_prob: float = 0.0  # probability of a wall on each side (left/right/top/bottom) of each corridor
    wind: float = 0.0  # constant wind acceleration per episode, per axis uniform in [-wind, wind]
    gust_sigma: float = 0.0  # Ornstein-Uhlenbeck gust: g += -gust_theta*g*dt + gust_sigma*sqrt(dt)*N(0, 1)
    gust_theta: float = 0.5  # gust mean-reversion rate (1/s)
    obs_noise_pos: float = 0.0  # std of Gaussian noise on the observed position (the env's state stays exact)
    obs_noise_vel: float = 0.0  # std of Gaussian noise on the observed velocity
    action_noise: float = 0.0  # std of Gaussian noise added to the action before the env clips it
    delay: List[int] = field(default_factory=lambda: [0, 0])  # actuation delay in steps, drawn per episode


@dataclass
class TaskConfig:
    """task.*: which level of the family is flown (``conf/task/*.yaml``; ``docs/task.md``)."""

    name: str = PAPER  # the level; "paper" runs the paper's task exactly (its 6-D observation, bit for bit)
    num_planes: int = 3  # K planes (1-8)
    max_openings: int = 2  # openings a plane can have (1-2)
    observe_next: bool = False  # the observation also carries the next plane's opening (lookahead)
    observation: str = "absolute"  # "absolute" (lengths / box) or "relative" (half sizes, steps to go; task.md)
    hit_wall_penalty: float = 50.0  # subtracted when a wall is touched (as a missed window)
    window_rewards: Optional[List[float]] = None  # per plane; None: the paper's 40/80/150 for K=3, else 40..150
    track: Optional[List[Any]] = None  # a fixed track (list of planes, docs/task.md); replaces the ranges' layout
    train: RangesConfig = field(default_factory=RangesConfig)  # ranges of training episodes
    heldout: RangesConfig = field(default_factory=RangesConfig)  # wider ranges for held-out evaluation


def task_from(cfg) -> TaskConfig:
    """A :class:`TaskConfig` from a mapping, an OmegaConf node, a level name or a TaskConfig; validated. This is
    where a level enters: the TaskConfig it returns is the validated object every later function takes as is
    (given back unchecked to a second call)."""
    if isinstance(cfg, TaskConfig):
        if getattr(cfg, "_validated", False):
            return cfg
        task = cfg
    elif cfg is None:
        task = TaskConfig()
    elif isinstance(cfg, str):
        from uav_snn_rl.conf import load_task_yaml

        return task_from(load_task_yaml(cfg))
    else:
        if not isinstance(cfg, dict):
            from omegaconf import OmegaConf

            cfg = OmegaConf.to_container(cfg, resolve=True)
        data = dict(cfg)
        unknown = set(data) - {f.name for f in fields(TaskConfig)}
        if unknown:
            raise ValueError(f"task.{sorted(unknown)[0]} is not a task setting")
        for key in RANGE_SETS:
            ranges = dict(data.get(key) or {})
            bad = set(ranges) - {f.name for f in fields(RangesConfig)}
            if bad:
                raise ValueError(f"task.{key}.{sorted(bad)[0]} is not a range setting")
            data[key] = RangesConfig(**ranges)
        task = TaskConfig(**data)
    check_task(task)
    object.__setattr__(task, "_validated", True)
    return task


def check_range_set(name: str) -> None:
    if name not in RANGE_SETS:
        refuse("ranges", name, f"one of {', '.join(RANGE_SETS)}")


PAPER_LAYOUT = ("box", "entry_x", "corridor_length")  # the paper track's geometry (env.*); a level has its own


def level_task(task: TaskConfig, params: TaskParams) -> TaskConfig:
    """The level flown with these ``env.*`` values: every :class:`TaskParams` field applies to a level (the
    start's ``window_center_*`` is its nominal centre, the curriculum's too), except the paper track's own
    geometry, refused in one line (a level's planes are ``task.*.entry_x``/``spacing`` or ``task.track``, its
    ranges checked against the box 100). ``env.window_rewards`` is a level's stage rewards when it has 3 planes
    and no ``task.window_rewards``, and is refused otherwise."""
    paper = TaskParams()
    for name in PAPER_LAYOUT:
        if getattr(params, name) != getattr(paper, name):
            rule = f"{getattr(paper, name)!r} with task={task.name} (a level's planes: task.train/heldout, task.track)"
            refuse(f"env.{name}", getattr(params, name), rule)
    if params.window_rewards == paper.window_rewards:
        return task
    if task.window_rewards is not None or task.num_planes != NUM_WINDOWS:
        rule = f"{paper.window_rewards!r} with task={task.name}: its stage rewards are task.window_rewards"
        refuse("env.window_rewards", params.window_rewards, rule)
    level = replace(task, window_rewards=list(params.window_rewards))
    object.__setattr__(level, "_validated", True)
    return level


def task_dict(task: TaskConfig) -> dict:
    return asdict(task)


def is_paper(task) -> bool:
    return task is None or (task if isinstance(task, str) else task.name) == PAPER


def stage_rewards(task: TaskConfig) -> tuple[float, ...]:
    """The reward for passing each plane: the paper's (40, 80, 150) for 3 planes, else a ramp from 40 to 150."""
    if task.window_rewards is not None:
        return tuple(float(r) for r in task.window_rewards)
    k = task.num_planes
    if k == 3:
        return (40.0, 80.0, 150.0)
    return tuple(40.0 + (150.0 - 40.0) * i / max(1, k - 1) for i in range(k)) if k > 1 else (150.0,)


def feature_count(task: TaskConfig) -> int:
    """Width of the agent's observation for a level (6 for the paper task)."""
    if is_paper(task):
        return 6
    if task.observation == "relative":
        return 16 + (8 if task.observe_next else 0)
    return 15 + (6 if task.observe_next else 0)


# ----------------------------------------------------------------------------------------------- checks


def _number(key, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        refuse(key, value, "a finite number")
    return float(value)


def _fail(key: str, value, rule: str):  # every refusal is worded by envs/refusals.py
    refuse(f"task.{key}", value, rule)


def _finite(key: str, value) -> float:
    return _number(f"task.{key}", value)


def _check_range(key: str, value, lo_bound: float, hi_bound: float, positive: bool = False) -> None:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        _fail(key, value, "a [low, high] pair")
    lo, hi = (_finite(key, v) for v in value)
    if lo > hi:
        _fail(key, list(value), "a [low, high] pair with low <= high")
    if positive and lo <= 0:
        _fail(key, list(value), "> 0")
    if lo < lo_bound or hi > hi_bound:
        _fail(key, list(value), f"inside [{lo_bound:g}, {hi_bound:g}] (the box)")


def check_ranges(prefix: str, ranges: RangesConfig, num_planes: int, box: float = 100.0) -> None:
    """Refuse ranges that cannot give a valid layout, naming the key."""
    _check_range(f"{prefix}.entry_x", ranges.entry_x, 0.0, box)
    _check_range(f"{prefix}.spacing", ranges.spacing, 0.0, box, positive=True)
    last = ranges.entry_x[1] + (num_planes - 1) * ranges.spacing[1]
    if ranges.entry_x[0] <= 0 or last >= box:
        _fail(
            f"{prefix}.entry_x",
            list(ranges.entry_x),
            f"such that all {num_planes} planes lie inside (0, {box:g}) "
            f"(the last can reach {last:g} with spacing {list(ranges.spacing)})",
        )
    _check_range(f"{prefix}.center_y", ranges.center_y, 0.0, box)
    _check_range(f"{prefix}.center_z", ranges.center_z, 0.0, box)
    _check_range(f"{prefix}.width", ranges.width, 0.0, box, positive=True)
    _check_range(f"{prefix}.height", ranges.height, 0.0, box, positive=True)
    for name in ("ellipse_prob", "second_opening_prob", "wall_prob"):
        p = _finite(f"{prefix}.{name}", getattr(ranges, name))
        if not 0.0 <= p <= 1.0:
            _fail(f"{prefix}.{name}", p, "a probability in [0, 1]")
    for name in ("wind", "gust_sigma", "gust_theta", "obs_noise_pos", "obs_noise_vel", "action_noise"):
        if _finite(f"{prefix}.{name}", getattr(ranges, name)) < 0:
            _fail(f"{prefix}.{name}", getattr(ranges, name), ">= 0")
    delay = ranges.delay
    if (
        not isinstance(delay, (list, tuple))
        or len(delay) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in delay)
        or not 0 <= delay[0] <= delay[1] <= MAX_DELAY
    ):
        _fail(f"{prefix}.delay", delay, f"a [low, high] pair of whole steps with 0 <= low <= high <= {MAX_DELAY}")


def check_task(task: TaskConfig, box: float = 100.0) -> None:
    k = task.num_planes
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_PLANES:
        _fail("num_planes", k, f"a whole number in 1-{MAX_PLANES}")
    if task.max_openings not in (1, 2):
        _fail("max_openings", task.max_openings, "1 or 2")
    if task.observation not in OBSERVATIONS:
        _fail("observation", task.observation, f"one of {', '.join(OBSERVATIONS)}")
    if _finite("hit_wall_penalty", task.hit_wall_penalty) < 0:
        _fail("hit_wall_penalty", task.hit_wall_penalty, ">= 0")
    if task.window_rewards is not None:
        if len(task.window_rewards) != k:
            _fail("window_rewards", list(task.window_rewards), f"one reward per plane ({k} values)")
        for r in task.window_rewards:
            _finite("window_rewards", r)
    if is_paper(task):
        _check_paper(task)
    for key in RANGE_SETS:
        check_ranges(key, getattr(task, key), k, box)
        if getattr(task, key).second_opening_prob > 0 and task.max_openings < 2:
            _fail(f"{key}.second_opening_prob", getattr(task, key).second_opening_prob, "0 with max_openings=1")
    if task.track is not None:
        check_track(task.track, task, box)


def _check_paper(task: TaskConfig) -> None:
    """The paper task runs the paper env, which reads no ``task.*`` key: a changed one is refused (its
    geometry and rewards are ``env.*``), never ignored."""
    paper, ranges = TaskConfig(), RangesConfig()
    changed = [(f.name, getattr(task, f.name)) for f in fields(TaskConfig) if f.name not in (*RANGE_SETS, "name")]
    for key in RANGE_SETS:
        changed += [(f"{key}.{f.name}", getattr(getattr(task, key), f.name)) for f in fields(RangesConfig)]
    for key, value in changed:
        default = getattr(ranges, key.split(".")[1]) if "." in key else getattr(paper, key)
        if value != default:
            _fail(key, value, f"{default!r} with task.name=paper (the paper task is fixed: name a changed level)")


# ------------------------------------------------------------------------------------ fixed tracks


def check_track(track, task: TaskConfig, box: float = 100.0, prefix: str = "task.track") -> None:
    """A fixed track: a list of planes ``{x, openings: [{y, z, w, h, shape}], walls: [sides]}``; refused
    with one line naming the key when a plane is out of order or outside the box, an opening lies outside
    the box, a size is <= 0, a shape or side is unknown, or the count of planes is outside 1-8."""
    if not isinstance(track, (list, tuple)) or not 1 <= len(track) <= MAX_PLANES:
        refuse(prefix, track, f"a list of 1-{MAX_PLANES} planes")
    if len(track) != task.num_planes:
        refuse(prefix, f"{len(track)} planes", f"task.num_planes={task.num_planes} planes")
    last = 0.0
    for i, plane in enumerate(track):
        key = f"{prefix}[{i}]"
        if not isinstance(plane, dict) or set(plane) - {"x", "openings", "walls"}:
            refuse(key, plane, "a mapping with keys x, openings and optionally walls")
        x = _number(f"{key}.x", plane.get("x"))
        if not last < x < box:
            refuse(f"{key}.x", x, f"inside ({last:g}, {box:g}) (planes in increasing x, inside the box)")
        last = x
        openings = plane.get("openings")
        if not isinstance(openings, (list, tuple)) or not 1 <= len(openings) <= task.max_openings:
            refuse(f"{key}.openings", openings, f"a list of 1-{task.max_openings} openings")
        for j, o in enumerate(openings):
            _check_opening(f"{key}.openings[{j}]", o, box)
        walls = plane.get("walls") or []
        if not isinstance(walls, (list, tuple)) or set(walls) - set(WALL_SIDES) or (walls and i == 0):
            rule = f"a list of sides from {WALL_SIDES}" + (
                " (the first plane has no corridor before it)" if i == 0 else ""
            )
            refuse(f"{key}.walls", walls, rule)


def _check_opening(key: str, o, box: float) -> None:
    if not isinstance(o, dict) or set(o) - {"y", "z", "w", "h", "shape"} or not {"y", "z", "w", "h"} <= set(o):
        refuse(key, o, "a mapping with keys y, z, w, h and optionally shape")
    for c in ("y", "z"):
        v = _number(f"{key}.{c}", o[c])
        if not 0.0 <= v <= box:
            refuse(f"{key}.{c}", v, f"inside [0, {box:g}] (the box)")
    for s in ("w", "h"):
        v = _number(f"{key}.{s}", o[s])
        if not 0.0 < v <= box:
            refuse(f"{key}.{s}", v, f"in (0, {box:g}]")
    if o.get("shape", "rectangle") not in SHAPES:
        refuse(f"{key}.shape", o.get("shape"), f"one of {', '.join(SHAPES)}")
