"""Pictures of flights: UAVWindow-v0's rgb_array frames, RecordVideo, the scene from the params, the flights GIF/MP4."""

from __future__ import annotations

import importlib.util

import gymnasium
import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import EVENT_NAMES, EnvSpec, TaskParams
from uav_snn_rl.envs import render as R
from uav_snn_rl.envs.gym_env import UAVWindowGymEnv

SIZE = (128, 96)
HAS_MOVIEPY = importlib.util.find_spec("moviepy") is not None


def fly(env, steps=60, seed=0, lateral=0.0):
    """A forward flight (steering to the centre); returns the xyz path and the last info."""
    obs, _ = env.reset(seed=seed)
    path = [obs[:3].tolist()]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step([0.7, (50 - obs[1]) * 0.05 + lateral, (50 - obs[2]) * 0.05])
        path.append(obs[:3].tolist())
        if term or trunc:
            break
    return path, info


def test_rgb_array_frames_show_the_flight():
    env = gymnasium.make("UAVWindow-v0", render_mode="rgb_array", render_size=SIZE)
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] > 0
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (SIZE[1], SIZE[0], 3) and first.dtype == np.uint8
    for _ in range(20):
        env.step([0.7, 0.0, 0.0])
    later = env.render()
    assert later.shape == first.shape and not np.array_equal(first, later)  # the path (and title) grew
    env.close()


def test_no_render_mode_renders_nothing_and_bad_modes_raise():
    env = gymnasium.make("UAVWindow-v0").unwrapped
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(ValueError, match="human"):
        UAVWindowGymEnv(render_mode="human")
    with pytest.raises(ValueError, match="render_size"):
        UAVWindowGymEnv(render_mode="rgb_array", render_size=(5, 5))


@pytest.mark.skipif(not HAS_MOVIEPY, reason="moviepy is not installed: test_render_collection checks the frames")
def test_record_video_writes_a_video_file(tmp_path):
    env = gymnasium.make("UAVWindow-v0", render_mode="rgb_array", render_size=SIZE)
    folder = tmp_path / "videos"
    env = gymnasium.wrappers.RecordVideo(env, str(folder), episode_trigger=lambda ep: True, disable_logger=True)
    _, info = fly(env)
    env.close()
    videos = list(folder.glob("*.mp4"))
    assert info["success"] and len(videos) == 1 and videos[0].stat().st_size > 1000


def test_render_collection_frames_are_one_per_reset_and_step():
    """Without moviepy this is what RecordVideo would encode: one frame after the reset and after every step."""
    env = gymnasium.make("UAVWindow-v0", render_mode="rgb_array", render_size=SIZE)
    env = gymnasium.wrappers.RenderCollection(env)
    path, _ = fly(env, steps=12)
    frames = env.render()
    assert len(frames) == len(path) == 13
    assert all(f.shape == (SIZE[1], SIZE[0], 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])


def test_scene_is_drawn_from_the_params():
    params = TaskParams(box=120.0, entry_x=40.0, corridor_length=20.0, window_center_y=30.0, window_center_z=70.0)
    ax = Figure().add_subplot(projection="3d")
    R.draw_scene(ax, params, (16.0, 10.0))
    openings = [line for line in ax.lines if line.get_color() == "tab:blue"]
    assert sorted({float(line.get_data_3d()[0][0]) for line in openings}) == [40.0, 60.0, 80.0]
    for line in openings:
        _, ys, zs = line.get_data_3d()
        assert (ys.min(), ys.max(), zs.min(), zs.max()) == (22.0, 38.0, 65.0, 75.0)
    assert ax.get_xlim() == ax.get_ylim() == (0.0, 120.0) and tuple(ax.get_zlim()) == (0.0, 120.0)
    pieces = R._wall_pieces(params, 40.0, 16.0, 10.0)  # the wall of a plane: 4 pieces around its opening
    assert len(pieces) == 4 and all((p[:, 0] == 40.0).all() for p in pieces)
    area = sum(np.ptp(p[:, 1]) * np.ptp(p[:, 2]) for p in pieces)
    assert area == pytest.approx(120.0**2 - 16.0 * 10.0)
    default = R.render_frame(EnvSpec(), [[30, 50, 50]], size=SIZE)
    other = R.render_frame(EnvSpec(params=params), [[30, 50, 50]], size=SIZE, window_size=(16.0, 10.0))
    assert not np.array_equal(default, other)


def test_render_frame_size_and_bad_input():
    frame = R.render_frame(EnvSpec(), [[30, 50, 50], [31, 50, 50]], size=(101, 77))
    assert frame.shape == (77, 101, 3) and frame.dtype == np.uint8
    assert R.render_frame(EnvSpec(), [], size=SIZE).shape == (SIZE[1], SIZE[0], 3)  # the empty scene
    with pytest.raises(ValueError, match="x, y, z"):
        R.render_frame(EnvSpec(), [[1, 2]], size=SIZE)
    with pytest.raises(ValueError, match="150"):
        R.render_frame(EnvSpec(), [[30, 50, 50]], size=SIZE, window_size=150.0)
    with pytest.raises(ValueError, match="3-D axis"):
        R.draw_scene(Figure().add_subplot(), TaskParams(), 20.0)


def flights(n=8):
    env = gymnasium.make("UAVWindow-v0")
    out = []
    for i in range(n):
        path, info = fly(env, seed=i, lateral=0.0 if i % 3 else 0.5)
        out.append({"xyz": path, "success": info["success"], "event": EVENT_NAMES[info["event"]]})
    return out


def test_flights_gif_without_ffmpeg(tmp_path, monkeypatch):
    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", str(tmp_path / "no-ffmpeg-here"))
    trajectories = flights()
    assert {t["event"] for t in trajectories} >= {"success", "missed_window"}
    written = R.write_flights_animation(
        trajectories, EnvSpec(), tmp_path / "out" / "flights.gif", fps=8, size=(240, 200)
    )
    assert written == [tmp_path / "out" / "flights.gif"]
    with Image.open(written[0]) as gif:
        assert gif.is_animated and gif.n_frames >= max(len(t["xyz"]) for t in trajectories)
    msg = R.ffmpeg_missing_message()
    assert "ffmpeg" in msg and "\n" not in msg


def test_flights_mp4_beside_the_gif_when_ffmpeg_exists(tmp_path, monkeypatch):
    ffmpeg = None
    if importlib.util.find_spec("imageio_ffmpeg") is not None:  # a binary shipped by a pip package
        import imageio_ffmpeg

        ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
    elif R._ffmpeg_available():
        ffmpeg = matplotlib.rcParams["animation.ffmpeg_path"]
    if ffmpeg is None:
        pytest.skip("no ffmpeg here (neither on PATH nor from imageio-ffmpeg)")
    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", ffmpeg)
    written = R.write_flights_animation(flights(2), EnvSpec(), tmp_path / "flights", fps=5, size=(160, 120))
    assert written == [tmp_path / "flights.gif", tmp_path / "flights.mp4"]
    assert all(p.stat().st_size > 1000 for p in written)


def test_flights_animation_bad_input(tmp_path):
    good = [{"xyz": [[30, 50, 50], [31, 50, 50]], "success": False, "event": "timeout"}]
    for bad, pattern in [
        ([], "non-empty"),
        ([{"xyz": [[1, 2, 3]]}], "keys"),
        ([{"xyz": [], "success": False, "event": "timeout"}], "empty"),
        ([{"xyz": [[1, 2]], "success": False, "event": "timeout"}], r"trajectories\[0\]"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            R.write_flights_animation(bad, EnvSpec(), tmp_path / "a.gif")
    with pytest.raises(ValueError, match="GIF"):
        R.write_flights_animation(good, EnvSpec(), tmp_path / "a.png")
    with pytest.raises(ValueError, match="fps"):
        R.write_flights_animation(good, EnvSpec(), tmp_path / "a.gif", fps=0)
