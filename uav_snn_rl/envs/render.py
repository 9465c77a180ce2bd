"""Pictures of flights: the box, the window planes with their openings, and trajectories (matplotlib, Agg, no screen).

Everything is drawn from an :class:`~uav_snn_rl.envs.spec.EnvSpec` (its physics and opening size; the scene
helpers take its ``params``), so a task with other planes, centres or box is drawn as it is.

- :func:`draw_scene` draws the task on a 3-D axis;
- :func:`render_frame` returns one ``[H, W, 3]`` uint8 frame of a flight (``UAVWindow-v0``'s ``rgb_array``);
- :func:`write_flights_animation` writes an animated GIF of several flights (``evaluate()``'s
  ``results["trajectories"]``) growing step by step, and an MP4 beside it when ffmpeg is on PATH.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from uav_snn_rl.envs.dynamics import ENDING_EVENTS, TaskParams

EVENT_COLORS = {
    "success": "tab:green",
    "missed_window": "tab:red",
    "out_of_bounds": "tab:purple",
    "timeout": "tab:orange",
    "crashed": "tab:brown",
}
_DPI = 100
BODY_DRAW_SIZE = 5.0  # task units of a drawn quadrotor arm (12x the Crazyflie's 0.4 units: visible in the box)


def body_segments(xyz, quaternion, size: float = BODY_DRAW_SIZE) -> list[np.ndarray]:
    """The quadrotor at ``xyz`` with attitude ``quaternion`` (w, x, y, z; body to world) as three ``[2, 3]``
    segments: its two arms (the X frame, magnified to ``size``) and its thrust axis (body z, half as long)."""
    w, x, y, z = (float(v) for v in quaternion)
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    c = np.asarray(xyz, dtype=np.float64)
    arm1, arm2 = rot @ np.array([1.0, 1.0, 0.0]) / math.sqrt(2), rot @ np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    up = rot[:, 2]
    return [np.stack([c - size * a, c + size * a]) for a in (arm1, arm2)] + [np.stack([c, c + 0.5 * size * up])]


def draw_body(ax, xyz, quaternion, color: str, lw: float = 1.0) -> list:
    """:func:`body_segments` drawn on a 3-D axis; returns the three lines (an animation moves their data)."""
    return [ax.plot(*seg.T, color=color, lw=lw)[0] for seg in body_segments(xyz, quaternion)]


def window_extent(params: TaskParams, window_size) -> tuple[float, float]:
    """The opening (w, h) from a size ``w`` (square) or a pair ``(w, h)``; ValueError when outside (0, box]."""
    size = np.asarray(window_size, dtype=np.float64).reshape(-1)
    if size.shape not in ((1,), (2,)):
        raise ValueError(f"window_size must be a number or (w, h), got {window_size!r}")
    params.check_window_size(float(size.min()) if np.isfinite(size).all() else float("nan"))
    params.check_window_size(float(size.max()))
    return float(size[0]), float(size[-1])


def _wall_pieces(params: TaskParams, x: float, w: float, h: float) -> list[np.ndarray]:
    """The plane x = const as up to 4 rectangles around the opening (clipped to the box)."""
    b, cy, cz = params.box, params.window_center_y, params.window_center_z
    y0, y1 = max(0.0, cy - w / 2), min(b, cy + w / 2)
    z0, z1 = max(0.0, cz - h / 2), min(b, cz + h / 2)
    rects = [(0.0, b, 0.0, z0), (0.0, b, z1, b), (0.0, y0, z0, z1), (y1, b, z0, z1)]
    return [
        np.array([[x, ya, za], [x, yb, za], [x, yb, zb], [x, ya, zb]])
        for ya, yb, za, zb in rects
        if yb - ya > 1e-9 and zb - za > 1e-9
    ]


def opening_outline(o: dict, n: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """(ys, zs) of an opening's outline (a rectangle or the ellipse inscribed in it); ``o`` as in a track."""
    cy, cz, hw, hh = o["y"], o["z"], o["w"] / 2, o["h"] / 2
    if o.get("shape", "rectangle") == "ellipse":
        t = np.linspace(0, 2 * np.pi, n)
        return cy + hw * np.cos(t), cz + hh * np.sin(t)
    return np.array([cy - hw, cy + hw, cy + hw, cy - hw, cy - hw]), np.array(
        [cz - hh, cz - hh, cz + hh, cz + hh, cz - hh]
    )


def corridor_walls(track: list[dict]) -> list[tuple[float, float, str, float]]:
    """``(x from, x to, side, position)`` of every wall of a track, as the env places them
    (:func:`~uav_snn_rl.envs.layouts.track_layout`; docs/task.md)."""
    from uav_snn_rl.envs.layouts import track_layout
    from uav_snn_rl.envs.tasks import WALL_SIDES, TaskConfig

    task = TaskConfig(name="track", num_planes=len(track), max_openings=max(len(p["openings"]) for p in track))
    walls = track_layout(track, task, 1).walls[0].tolist()  # [K, 4]; +-inf where a side is open
    return [
        (track[k - 1]["x"], track[k]["x"], side, walls[k][i])
        for k in range(1, len(track))
        for i, side in enumerate(WALL_SIDES)
        if math.isfinite(walls[k][i])
    ]


def draw_track(ax, track: list[dict], color: str = "tab:blue", lw: float = 1.4) -> None:
    """A task-family track on the 3-D axis ``ax``: each opening's outline on its plane, each wall a translucent
    strip along its corridor."""
    for plane in track:
        for o in plane["openings"]:
            ys, zs = opening_outline(o)
            ax.plot(np.full(len(ys), plane["x"]), ys, zs, color=color, lw=lw)
    strips = []
    for x0, x1, side, pos in corridor_walls(track):
        lo, hi = 0.0, 100.0
        if side in ("left", "right"):
            strips.append(np.array([[x0, pos, lo], [x1, pos, lo], [x1, pos, hi], [x0, pos, hi]]))
        else:
            strips.append(np.array([[x0, lo, pos], [x1, lo, pos], [x1, hi, pos], [x0, hi, pos]]))
    if strips:
        ax.add_collection3d(Poly3DCollection(strips, facecolor="0.4", edgecolor="none", alpha=0.18))


def draw_scene(ax, params: TaskParams, window_size, track: list[dict] | None = None) -> None:
    """Draw the box (edges), every window plane (a translucent wall) and its opening (an outline) on the
    3-D axis ``ax``, and set the axis limits, labels and view. ``track`` (a task-family layout, docs/task.md):
    draw its openings and walls instead of the paper task's windows."""
    if getattr(ax, "name", None) != "3d":
        raise ValueError("draw_scene needs a 3-D axis (fig.add_subplot(projection='3d'))")
    if track is not None:
        _draw_box(ax, params.box)
        draw_track(ax, track)
        return
    w, h = window_extent(params, window_size)
    b = params.box
    _draw_box(ax, b)  # also sets the limits, labels and view
    walls = [piece for x in params.planes for piece in _wall_pieces(params, x, w, h)]
    ax.add_collection3d(Poly3DCollection(walls, facecolor="steelblue", edgecolor="none", alpha=0.22))
    cy, cz = params.window_center_y, params.window_center_z
    ys = np.clip(np.array([cy - w / 2, cy + w / 2, cy + w / 2, cy - w / 2, cy - w / 2]), 0, b)
    zs = np.clip(np.array([cz - h / 2, cz - h / 2, cz + h / 2, cz + h / 2, cz - h / 2]), 0, b)
    for x in params.planes:
        ax.plot(np.full(5, x), ys, zs, color="tab:blue", lw=1.4)


def _draw_box(ax, b: float) -> None:
    for i in range(3):  # the 12 edges of the box
        for u in (0.0, b):
            for v in (0.0, b):
                pts = np.zeros((2, 3))
                pts[:, i] = (0.0, b)
                pts[:, (i + 1) % 3], pts[:, (i + 2) % 3] = u, v
                ax.plot(*pts.T, color="0.6", lw=0.6)
    _style_box(ax, b)


def _style_box(ax, b: float) -> None:
    ticks = (0.0, b / 2, b)  # few tick labels: text is most of a 3-D frame's drawing time
    ax.set(
        xlim=(0, b),
        ylim=(0, b),
        zlim=(0, b),
        xlabel="x",
        ylabel="y",
        zlabel="z",
        xticks=ticks,
        yticks=ticks,
        zticks=ticks,
    )
    ax.set_box_aspect((1, 1, 1), zoom=0.92)
    ax.view_init(elev=16, azim=-58)
    ax.tick_params(labelsize=6, pad=0)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
        axis.label.set_size(8)
        axis._axinfo["grid"]["color"] = (0.85, 0.85, 0.85, 1.0)


def _figure(size: tuple[int, int]):
    w, h = size
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0.0, right=0.96, bottom=0.04, top=0.95)
    return fig, ax


def _as_path(path_xyz, name: str = "path_xyz") -> np.ndarray:
    pts = np.asarray(path_xyz, dtype=np.float64)
    if pts.size == 0:
        return np.zeros((0, 3))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"{name} must be a list of [x, y, z] points, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{name} must be finite")
    return pts


def _pixels(fig, size: tuple[int, int]) -> np.ndarray:
    fig.canvas.draw()
    return _canvas_pixels(fig, size)


def _canvas_pixels(fig, size: tuple[int, int]) -> np.ndarray:
    """The canvas's last drawn picture as ``[H, W, 3]`` uint8."""
    rgba = np.asarray(fig.canvas.buffer_rgba())
    out = np.full((size[1], size[0], 3), 255, dtype=np.uint8)  # exact size even if Agg rounds a pixel
    h, w = min(rgba.shape[0], size[1]), min(rgba.shape[1], size[0])
    out[:h, :w] = rgba[:h, :w, :3]
    return out


class FrameRenderer:
    """Draws the scene of an env ``spec`` once (``window_size``: another opening, a size or ``(w, h)``; None: the
    spec's); :meth:`frame` only updates the flight's line (what ``UAVWindow-v0`` uses). ``track`` (a level's
    episode, the yaml form): its openings and walls instead of the paper task's windows."""

    def __init__(self, spec, size: tuple[int, int] = (480, 360), track=None, window_size=None):
        self.key = _scene_key(spec, size, track, window_size)
        self.size = tuple(int(v) for v in size)
        self.fig, self.ax = _figure(self.size)
        draw_scene(self.ax, spec.params, _window_of(spec, window_size), track)
        (self.line,) = self.ax.plot([], [], [], color="tab:red", lw=1.6)
        (self.head,) = self.ax.plot([], [], [], "o", color="tab:red", ms=4)

    def matches(self, spec, size, track=None, window_size=None) -> bool:
        return self.key == _scene_key(spec, size, track, window_size)

    def frame(self, path_xyz) -> np.ndarray:
        pts = _as_path(path_xyz)
        self.line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
        self.head.set_data_3d(pts[-1:, 0], pts[-1:, 1], pts[-1:, 2])
        self.ax.set_title(f"step {max(len(pts) - 1, 0)}", fontsize=8)
        return _pixels(self.fig, self.size)

    def close(self) -> None:
        self.fig.clear()


def _window_of(spec, window_size):
    return spec.window_size if window_size is None else window_size


def _scene_key(spec, size, track, window_size) -> tuple:
    return (spec.params, window_extent(spec.params, _window_of(spec, window_size)), tuple(size), track)


def render_frame(spec, path_xyz, size: tuple[int, int] = (480, 360), window_size=None) -> np.ndarray:
    """One ``[H, W, 3]`` uint8 picture (``size`` = (W, H)) of the env ``spec``'s task and the flight ``path_xyz``
    so far (``window_size``: another opening than the spec's, a size or ``(w, h)``)."""
    renderer = FrameRenderer(spec, size, window_size=window_size)
    try:
        return renderer.frame(path_xyz)
    finally:
        renderer.close()


def ffmpeg_missing_message() -> str:
    return (
        "MP4 skipped: ffmpeg is not on PATH (install it, e.g. `apt-get install ffmpeg`, `conda install ffmpeg` "
        "or `brew install ffmpeg`); the GIF was written"
    )


def _ffmpeg_available() -> bool:
    return shutil.which(matplotlib.rcParams["animation.ffmpeg_path"]) is not None


def _check_trajectories(trajectories) -> list[dict]:
    if not isinstance(trajectories, (list, tuple)) or not trajectories:
        raise ValueError("trajectories must be a non-empty list of {'xyz', 'success', 'event'} dicts")
    flights = []
    for i, t in enumerate(trajectories):
        if not isinstance(t, dict) or not {"xyz", "success", "event"} <= set(t):
            raise ValueError(f"trajectories[{i}] must be a dict with keys 'xyz', 'success', 'event', got {t!r:.80}")
        pts = _as_path(t["xyz"], f"trajectories[{i}]['xyz']")
        if len(pts) == 0:
            raise ValueError(f"trajectories[{i}]['xyz'] is empty")
        event = str(t["event"])
        flight = {"xyz": pts, "success": bool(t["success"]), "event": event, "layout": t.get("layout")}
        if t.get("attitude") is not None:  # a body with an attitude (the quadrotor): one quaternion per point
            att = np.asarray(t["attitude"], dtype=np.float64)
            if att.shape != (len(pts), 4) or not np.isfinite(att).all():
                raise ValueError(f"trajectories[{i}]['attitude'] must be one finite quaternion per point")
            flight["attitude"] = att
        flights.append(flight)
    return flights


def _animation_paths(path) -> tuple[Path, Path]:
    path = Path(path)
    if path.suffix.lower() not in ("", ".gif"):
        raise ValueError(f"path must name the GIF (*.gif, the MP4 goes beside it), got {str(path)!r}")
    gif = path.with_suffix(".gif")
    gif.parent.mkdir(parents=True, exist_ok=True)
    return gif, gif.with_suffix(".mp4")


class _Mp4Pipe:
    """Frames (``[H, W, 3]`` uint8) piped to ffmpeg as raw video: the frames the GIF writer drew, no second draw."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float):
        cmd = [
            shutil.which(matplotlib.rcParams["animation.ffmpeg_path"]),
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{size[0]}x{size[1]}",
            "-r",
            f"{fps}",
            "-i",
            "-",
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-vcodec",
            matplotlib.rcParams["animation.codec"],
            "-pix_fmt",
            "yuv420p",
            str(path),
        ]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def write(self, frame: np.ndarray) -> None:
        self.proc.stdin.write(np.ascontiguousarray(frame).tobytes())

    def close(self) -> None:
        _, err = self.proc.communicate()
        if self.proc.returncode != 0:
            raise RuntimeError(f"ffmpeg failed ({self.proc.returncode}): {err.decode(errors='replace').strip()}")


def write_flights_animation(trajectories, spec, path, fps: int = 10, size: tuple[int, int] = (480, 400)) -> list[Path]:
    """An animated GIF of the flights of the env ``spec`` (an :class:`~uav_snn_rl.envs.spec.EnvSpec`) growing
    step by step (and an MP4 beside it when ffmpeg is on PATH).

    ``trajectories``: ``[{"xyz": [[x, y, z], ...], "success": bool, "event": str}, ...]`` (as
    ``evaluate()`` returns them; with ``"attitude"``, one quaternion per point, the quadrotor's arms are drawn).
    The scene is drawn once; each frame only moves the lines' data.
    Returns the paths written: ``[gif]``, or ``[gif, mp4]``."""
    from matplotlib.animation import PillowWriter

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be > 0, got {fps!r}")
    flights = _check_trajectories(trajectories)
    params, window_size = spec.params, spec.window_size
    gif, mp4 = _animation_paths(path)
    fig, ax = _figure(size)
    if flights[0]["layout"] is None:
        draw_scene(ax, params, window_size)
    else:  # task-family flights: each its own track, in its flight's colour
        draw_scene(ax, params, window_size, flights[0]["layout"])
        for f in flights[1:]:
            draw_track(ax, f["layout"], EVENT_COLORS.get(f["event"], "0.3"), lw=0.7)
    lines = [ax.plot([], [], [], color=EVENT_COLORS.get(f["event"], "0.3"), lw=1.3, alpha=0.9)[0] for f in flights]
    bodies = [
        draw_body(ax, f["xyz"][0], f["attitude"][0], EVENT_COLORS.get(f["event"], "0.3")) if "attitude" in f else None
        for f in flights
    ]
    _legend(ax, flights)
    n_success = sum(f["success"] for f in flights)
    longest = max(len(f["xyz"]) for f in flights)
    frames = list(range(longest)) + [longest - 1] * max(1, int(fps) // 2)  # hold the end a moment
    writer = PillowWriter(fps=fps)
    pipe = _Mp4Pipe(mp4, size, fps) if _ffmpeg_available() else None
    with writer.saving(fig, str(gif), dpi=_DPI):
        try:
            for t in frames:
                for line, f, body in zip(lines, flights, bodies):
                    pts = f["xyz"][: t + 1]
                    line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
                    if body is not None:  # the quadrotor's arms and thrust axis at its current attitude
                        i = min(t, len(pts) - 1)
                        for seg_line, seg in zip(body, body_segments(pts[i], f["attitude"][i])):
                            seg_line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
                ax.set_title(f"{len(flights)} flights, {n_success} successful - step {t}", fontsize=8)
                writer.grab_frame()  # draws the figure once; the canvas keeps that picture for the MP4
                if pipe is not None:
                    pipe.write(_canvas_pixels(fig, size))
        finally:
            if pipe is not None:
                pipe.close()
    return [gif, mp4] if pipe is not None else [gif]


def _legend(ax, flights: list[dict]) -> None:
    counts = Counter(f["event"] for f in flights)
    events = (*ENDING_EVENTS, *sorted(set(counts) - set(ENDING_EVENTS)))
    handles = [
        matplotlib.lines.Line2D([], [], color=EVENT_COLORS.get(e, "0.3"), label=f"{e} ({counts[e]})")
        for e in events
        if counts[e]
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=7, frameon=False)
