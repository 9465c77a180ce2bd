"""The task family (docs/task.md) against an independent float64 implementation of its rules, the paper task
as its first member, bad input, and the level configs, the gymnasium adapter and a short training run."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.conf import TASK_LEVELS, load_task_yaml
from uav_snn_rl.envs import UAVTaskEnv, UAVWindowEnv, make_env, task_from
from uav_snn_rl.envs import dynamics as D
from uav_snn_rl.envs.layouts import layout_as_track
from uav_snn_rl.envs.tasks import TaskConfig, stage_rewards

# ------------------------------------------------------------------------------------------------
# An independent float64 reference: plain Python, one episode, written from docs/task.md
# ------------------------------------------------------------------------------------------------
BOX, DT, VMAX, BOUND, MAX_STEPS = 100.0, 0.5, 3.0, 0.7, 220
EVENT = {
    "none": 0,
    "passed_window": 1,
    "success": 2,
    "missed_window": 3,
    "out_of_bounds": 4,
    "timeout": 5,
    "hit_wall": 6,
}


def clip(v, lo, hi):
    return min(max(v, lo), hi)


def ref_inside(o, y, z):
    dy, dz, hw, hh = abs(y - o["y"]), abs(z - o["z"]), o["w"] / 2, o["h"] / 2
    if o.get("shape", "rectangle") == "ellipse":
        return (dy / hw) ** 2 + (dz / hh) ** 2 <= 1.0
    return dy <= hw and dz <= hh


def ref_nearest(plane, y, z):
    return min(plane["openings"], key=lambda o: abs(y - o["y"]) / (o["w"] / 2) + abs(z - o["z"]) / (o["h"] / 2))


def ref_walls(track, k):
    """(y_max, y_min, z_max, z_min) of the corridor into plane k: the outer edge of both planes' openings."""
    both = track[k - 1]["openings"] + track[k]["openings"]
    bounds = [
        max(o["y"] + o["w"] / 2 for o in both),
        min(o["y"] - o["w"] / 2 for o in both),
        max(o["z"] + o["h"] / 2 for o in both),
        min(o["z"] - o["h"] / 2 for o in both),
    ]
    sides = track[k].get("walls", [])
    return [
        b if s in sides else (math.inf if i % 2 == 0 else -math.inf)
        for i, (s, b) in enumerate(zip(("left", "right", "top", "bottom"), bounds))
    ]


def ref_step(s, action, track, rewards, wind=(0.0, 0.0, 0.0), wall_penalty=50.0):
    """One step of docs/task.md in float64; ``s`` = dict(pos, vel, target, passed, steps); returns
    (new s, reward, terminated, truncated, event name)."""
    K = len(track)
    pos, vel, t = list(s["pos"]), list(s["vel"]), s["target"]
    x_prev = pos[0]
    steps = s["steps"] + 1
    vel = [clip(v + (clip(a, -BOUND, BOUND) + w) * DT, -VMAX, VMAX) for v, a, w in zip(vel, action, wind)]
    pos = [p + v * DT for p, v in zip(pos, vel)]
    r = -0.1
    oob = any(p < 0 or p > BOX for p in pos)
    pos = [clip(p, 0.0, BOX) for p in pos]
    x, y, z = pos
    lat = abs(vel[1]) + abs(vel[2])
    if oob:
        r -= 50
    else:
        o = ref_nearest(track[min(t, K - 1)], y, z)
        r -= 0.003 * (abs(y - o["y"]) + abs(z - o["z"])) + 0.02 * lat
    plane = track[min(t, K - 1)]["x"]
    crossed = x_prev < plane <= x and not oob
    inside = any(ref_inside(o, y, z) for o in track[min(t, K - 1)]["openings"])
    passed_now, missed, success = crossed and inside, crossed and not inside, False
    passed = s["passed"]
    if passed_now:
        r += rewards[min(t, K - 1)]
        passed, t = passed + 1, t + 1
        if passed >= K:
            r += 200
            success = True
    if missed:
        r -= 50
    terminated = oob or missed or success
    hit = False
    if not terminated and 1 <= t < K:
        ymax, ymin, zmax, zmin = ref_walls(track, t)
        hit = y > ymax or y < ymin or z > zmax or z < zmin
        if hit:
            r -= wall_penalty
            terminated = True
    truncated = steps >= MAX_STEPS and not terminated
    if truncated and not passed_now:
        r -= 10
    ta = min(t, K - 1)
    pa = track[ta]["x"]
    o = ref_nearest(track[ta], y, z)
    r += clip(0.25 * (abs(pa - x_prev) - abs(pa - x)), -0.4, 0.4)
    r += clip(0.3 - 0.1 * (abs(y - o["y"]) / (o["w"] / 2) + abs(z - o["z"]) / (o["h"] / 2)), -0.3, 0.3)
    r -= 0.02 * lat
    if abs(x - pa) <= max(1.5, DT * VMAX + 0.5) and any(ref_inside(q, y, z) for q in track[ta]["openings"]):
        r += 0.1
    event = "none"
    if truncated:
        event = "timeout"
    if passed_now:
        event = "passed_window"
    if missed:
        event = "missed_window"
    if success:
        event = "success"
    if oob:
        event = "out_of_bounds"
    if hit:
        event = "hit_wall"
    new = {"pos": pos, "vel": vel, "target": t, "passed": passed, "steps": steps}
    return new, r, terminated, truncated, event


def _compare_rollouts(task, steps=120, batch=64, seed=0, wind=False, delay=0, actions=None):
    """Fly ``batch`` rows of the env and the float64 reference side by side with the same actions."""
    env = UAVTaskEnv(num_envs=batch, task=task, seed=seed)
    env.reset()
    tracks = [layout_as_track(env.layout, i) for i in range(batch)]
    winds = env.disturbances.wind.double().tolist() if wind else [(0.0, 0.0, 0.0)] * batch
    refs = [
        {
            "pos": env._state.pos[i].double().tolist(),
            "vel": env._state.vel[i].double().tolist(),
            "target": 0,
            "passed": 0,
            "steps": 0,
        }
        for i in range(batch)
    ]
    alive = [True] * batch
    history = [[(0.0, 0.0, 0.0)] * delay for _ in range(batch)]
    gen = torch.Generator().manual_seed(seed + 1)
    rewards = stage_rewards(env.task)
    seen = set()
    for n in range(steps):
        a = actions(n, env) if actions is not None else (torch.rand(batch, 3, generator=gen) * 2 - 1) * 0.9
        if actions is None:
            a[:, 0] = 0.2 + 0.6 * torch.rand(batch, generator=gen)
        out = env.step_outputs(a)
        for i in range(batch):
            if not alive[i]:
                continue
            ai = a[i].double().tolist()
            if delay:
                history[i].append(ai)
                ai = history[i].pop(0)
            refs[i], r, term, trunc, event = ref_step(refs[i], ai, tracks[i], rewards, winds[i])
            got = D.EVENT_NAMES[int(out["event"][i])]
            ended = D.EVENT_NAMES[D.EVENT_TIMEOUT] if trunc else event
            assert got == (ended if term or trunc else event), (n, i, got, event)
            assert abs(float(out["reward"][i]) - r) < 2e-3 * max(1.0, abs(r)), (n, i, float(out["reward"][i]), r)
            np.testing.assert_allclose(out["state"][i, :3].double().numpy(), refs[i]["pos"], atol=2e-3)
            seen.add(event)
            if term or trunc:
                alive[i] = False
        if not any(alive):
            break
    return seen


def _fixed_task(track, **kw) -> TaskConfig:
    return task_from({"name": "fixed", "num_planes": len(track), "track": track, **kw})


def _plane(x, *openings, walls=None):
    p = {"x": x, "openings": [dict(zip("yzwh", o[:4]), shape=o[4] if len(o) > 4 else "rectangle") for o in openings]}
    if walls:
        p["walls"] = walls
    return p


# ------------------------------------------------------------------------------------------------
# Rules against the reference
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("level", ["offsets", "shapes", "corridor"])
def test_each_level_matches_the_float64_reference(level):
    seen = _compare_rollouts(level, steps=140, batch=96, seed=3)
    assert {"missed_window", "passed_window"} <= seen


def test_walls_on_each_side_end_the_episode_with_hit_wall_as_the_reference():
    for side, push in (
        ("left", (0.0, 0.7, 0.0)),
        ("right", (0.0, -0.7, 0.0)),
        ("top", (0.0, 0.0, 0.7)),
        ("bottom", (0.0, 0.0, -0.7)),
    ):
        track = [_plane(40, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20), walls=[side])]
        task = _fixed_task(track)

        def actions(n, env, push=push):
            # straight through the first opening, then push sideways inside the corridor
            a = torch.tensor([[0.7, 0.0, 0.0]]).repeat(env.num_envs, 1)
            after = env._state.target >= 1
            a[after] = torch.tensor([0.1, *push[1:]])
            return a - torch.cat([torch.zeros(env.num_envs, 1), env._state.vel[:, 1:] * (~after).unsqueeze(-1)], -1)

        seen = _compare_rollouts(task, steps=120, batch=8, seed=5, actions=actions)
        assert "hit_wall" in seen, side


def test_ellipse_corners_miss_and_centres_pass():
    """Inside the w x h rectangle but outside the inscribed ellipse is a miss; the rectangle passes there."""
    for shape, expected in (("ellipse", D.EVENT_MISSED_WINDOW), ("rectangle", D.EVENT_PASSED_WINDOW)):
        task = _fixed_task(
            [_plane(60, (50, 50, 20, 20, shape)), _plane(70, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20))]
        )
        env = UAVTaskEnv(num_envs=2, task=task, seed=0)
        env.reset()
        # row 0 at a corner (9, 9) from the centre: (0.9^2 + 0.9^2) > 1; row 1 at the centre
        env._state = env._state._replace(
            pos=torch.tensor([[59.0, 59.0, 59.0], [59.0, 50.0, 50.0]]), vel=torch.tensor([[2.0, 0, 0], [2.0, 0, 0]])
        )
        out = env.step_outputs(torch.zeros(2, 3))
        assert int(out["event"][0]) == expected
        assert int(out["event"][1]) == D.EVENT_PASSED_WINDOW


def test_a_second_opening_counts():
    task = _fixed_task(
        [_plane(60, (30, 50, 10, 10), (70, 50, 10, 10)), _plane(70, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20))]
    )
    env = UAVTaskEnv(num_envs=3, task=task, seed=0)
    env.reset()
    env._state = env._state._replace(
        pos=torch.tensor([[59.0, 30.0, 50.0], [59.0, 70.0, 50.0], [59.0, 50.0, 50.0]]),
        vel=torch.tensor([[2.0, 0, 0]] * 3),
    )
    out = env.step_outputs(torch.zeros(3, 3))
    assert out["event"].squeeze(-1).tolist() == [D.EVENT_PASSED_WINDOW, D.EVENT_PASSED_WINDOW, D.EVENT_MISSED_WINDOW]


def test_constant_wind_and_delay_match_the_reference():
    task = task_from({"name": "w", "train": {"wind": 0.2, "delay": [2, 2]}})
    seen = _compare_rollouts(task, steps=100, batch=32, seed=2, wind=True, delay=2)
    assert seen


def test_gust_is_an_ornstein_uhlenbeck_process_with_its_stationary_variance():
    sigma, theta = 0.2, 0.5
    task = task_from({"name": "g", "train": {"gust_sigma": sigma, "gust_theta": theta}})
    env = UAVTaskEnv(num_envs=4096, task=task, seed=0, max_steps=10_000)
    env.reset()
    for _ in range(60):
        env.disturbances.apply(torch.zeros(4096, 3), env.rng, env.params.dt)
    phi = 1 - theta * DT
    expected = sigma**2 * DT / (1 - phi**2) * (1 - phi ** (2 * 60))
    assert abs(float(env.disturbances.gust.var()) / expected - 1) < 0.08


def test_observation_noise_leaves_the_true_state_exact():
    """Sensor noise changes what the agent sees, never the state, reward or events: the same episodes flown with
    and without it agree in everything but the features."""
    from uav_snn_rl.envs.observations import task_features

    noisy_task = task_from({"name": "n", "train": {"obs_noise_pos": 2.0, "obs_noise_vel": 0.3}})
    noisy, clean = (
        UAVTaskEnv(num_envs=64, task=noisy_task, seed=4),
        UAVTaskEnv(num_envs=64, task=task_from({"name": "n"}), seed=4),
    )
    noisy.reset()
    clean._state = noisy._state
    clean.track.set_packed(noisy.track.packed)
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        a = torch.rand(64, 3, generator=gen) - 0.3
        on, oc = noisy.step_outputs(a), clean.step_outputs(a)
        for k in ("state", "reward", "event", "done"):
            assert torch.equal(on[k], oc[k]), k
    exact = task_features(noisy._state, noisy.geometry(), noisy.task, noisy.params)
    assert torch.equal(oc["features"], exact)
    diff = on["features"] - exact
    assert 0.2 < float(diff[:, 3:6].std()) < 0.4  # the velocity noise's std 0.3
    assert 1.5 < float(diff[:, 1:3].std()) < 2.5  # the position noise's std 2


def test_the_paper_layout_in_the_family_env_is_the_paper_task_bit_for_bit():
    a = UAVWindowEnv(num_envs=128, seed=3)
    b = UAVTaskEnv(num_envs=128, task=TaskConfig(name="paper_layout"), seed=3)
    a.reset()
    b._state, b._episode_reward = a._state, a._episode_reward.clone()
    gen = torch.Generator().manual_seed(1)
    for _ in range(120):
        act = (torch.rand(128, 3, generator=gen) * 2 - 1) * 0.9
        act[:, 0] = 0.5
        oa, ob = a.step_outputs(act), b.step_outputs(act)
        for k in ("state", "reward", "done", "event", "passed_windows", "target_x", "episode_reward"):
            assert torch.equal(oa[k], ob[k]), k


def test_the_paper_task_keeps_its_six_dimensional_observation():
    env = make_env(num_envs=2, task="paper")
    assert env.observation_spec["observation"].shape[-1] == 6
    from uav_snn_rl.envs.tracks import PaperTrack

    # the one env with the paper track's parts: no level, no features, no disturbance drawn
    base = env.base_env
    assert isinstance(base, UAVWindowEnv) and base.task is None and isinstance(base.track, PaperTrack)
    assert "features" not in base.observation_spec.keys() and not base.disturbances.active


# ------------------------------------------------------------------------------------------------
# Levels, ranges, bad input
# ------------------------------------------------------------------------------------------------
def test_every_level_loads_and_its_heldout_ranges_contain_its_training_ranges():
    for name in TASK_LEVELS:
        task = task_from(load_task_yaml(name))
        assert task.name == name
        for key in ("entry_x", "spacing", "center_y", "center_z", "width", "height"):
            tr, ho = getattr(task.train, key), getattr(task.heldout, key)
            assert ho[0] <= tr[0] and tr[1] <= ho[1], (name, key)


def test_layouts_are_drawn_per_row_within_their_ranges():
    env = UAVTaskEnv(num_envs=512, task="shapes", ranges="heldout", seed=0)
    env.reset()
    lay, r = env.layout, env.task.heldout
    assert lay.planes[:, 0].min() >= r.entry_x[0] and lay.planes[:, 0].max() <= r.entry_x[1]
    assert (lay.planes.diff(dim=-1) >= r.spacing[0] - 1e-4).all()
    w = 2 * lay.half[..., 0][lay.valid]
    assert w.min() >= r.width[0] - 1e-4 and w.max() <= r.width[1] + 1e-4
    assert 0.3 < float(lay.ellipse[..., 0].float().mean()) < 0.7
    assert 0.35 < float(lay.valid[..., 1].float().mean()) < 0.65
    assert len({tuple(p) for p in lay.planes.tolist()}) > 500  # per row, not one draw for the batch


BAD_TASKS = [
    ({"num_planes": 9}, "task.num_planes"),
    ({"num_planes": 0}, "task.num_planes"),
    ({"train": {"width": [30, 10]}}, "task.train.width"),
    ({"train": {"width": [0, 10]}}, "task.train.width"),
    ({"heldout": {"center_y": [-5, 50]}}, "task.heldout.center_y"),
    ({"train": {"entry_x": [60, 90], "spacing": [10, 10]}}, "task.train.entry_x"),
    ({"train": {"delay": [2, 1]}}, "task.train.delay"),
    ({"train": {"wall_prob": 1.5}}, "task.train.wall_prob"),
    ({"train": {"wind": -1.0}}, "task.train.wind"),
    ({"max_openings": 1, "train": {"second_opening_prob": 0.5}}, "task.train.second_opening_prob"),
    ({"trian": {}}, "task.trian"),
    ({"window_rewards": [1.0, 2.0]}, "task.window_rewards"),
]


@pytest.mark.parametrize("override,key", BAD_TASKS)
def test_bad_task_settings_are_refused_naming_the_key(override, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.").replace("[", r"\[")):
        task_from({"name": "bad", **override})


BAD_TRACKS = [
    ([_plane(70, (50, 50, 20, 20)), _plane(60, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20))], r"track\[1\]\.x"),
    ([_plane(60, (50, 50, 20, 20)), _plane(70, (150, 50, 20, 20)), _plane(80, (50, 50, 20, 20))], r"openings\[0\]\.y"),
    ([_plane(60, (50, 50, 0, 20)), _plane(70, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20))], r"openings\[0\]\.w"),
    ([_plane(60, (50, 50, 20, 20)), _plane(70, (50, 50, 20, 20)), _plane(120, (50, 50, 20, 20))], r"track\[2\]\.x"),
    ([_plane(60, (50, 50, 20, 20, "star")), _plane(70, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20))], "shape"),
    (
        [_plane(60, (50, 50, 20, 20)), _plane(70, (50, 50, 20, 20), walls=["front"]), _plane(80, (50, 50, 20, 20))],
        "walls",
    ),
    ([_plane(60, (50, 50, 20, 20))], "task.num_planes=3"),
]


@pytest.mark.parametrize("track,key", BAD_TRACKS)
def test_bad_tracks_are_refused_naming_the_key_and_so_is_a_layout_passed_to_reset(track, key):
    with pytest.raises(ValueError, match=key):
        task_from({"name": "bad", "track": track})
    env = gym.make("UAVWindow-v0", task="offsets")
    with pytest.raises(ValueError, match=key.replace("task.track", "task").replace("task.num", "task.num")):
        env.reset(options={"layout": track})


# ------------------------------------------------------------------------------------------------
# Gymnasium, baselines, Hydra, training
# ------------------------------------------------------------------------------------------------
def test_gymnasium_make_takes_a_level_its_space_matches_and_a_layout_can_be_set():
    env = gym.make("UAVWindow-v0", task="offsets")
    torchrl_env = make_env(num_envs=1, task="offsets")
    assert env.observation_space.shape == tuple(torchrl_env.observation_spec["observation"].shape[1:])
    track = [_plane(60, (45, 55, 16, 12, "ellipse")), _plane(72, (52, 48, 20, 20)), _plane(84, (50, 50, 22, 18))]
    obs, info = env.reset(seed=1, options={"layout": track})
    assert env.observation_space.contains(obs)
    layout = env.unwrapped.layout  # the episode's track (not in info: every info holds arrays, docs/design.md)
    assert [p["x"] for p in layout] == [60.0, 72.0, 84.0]
    assert layout[0]["openings"][0]["shape"] == "ellipse"
    obs, _, _, _, info = env.step(np.array([0.7, 0.0, 0.0], dtype=np.float32))
    assert obs.shape == (21,) and info["steps"] == 1
    env.reset(seed=2)
    assert [p["x"] for p in env.unwrapped.layout] != [60.0, 72.0, 84.0]  # the given layout was for one episode


def test_the_layout_planner_flies_every_level():
    from uav_snn_rl.envs import EnvSpec
    from uav_snn_rl.evaluation.evaluate import evaluate

    for level in ("offsets", "corridor"):
        r = evaluate("pd", EnvSpec(task=level, ranges="heldout"), episodes=64, trajectories=2)
        assert r["success_rate"] >= 0.95, level
        assert r["task"] == level and r["ranges"] == "heldout" and "layout" in r["trajectories"][0]


def test_hydra_composes_every_level_and_refuses_a_bad_range(compose):
    from uav_snn_rl.training.config import ConfigError, validate

    for name in TASK_LEVELS:
        cfg = compose(f"task={name}")
        validate(cfg)
        assert cfg.task.name == name
    with pytest.raises(ConfigError, match=r"task\.train\.width"):
        validate(compose("task=offsets", "task.train.width=[30,10]"))
    with pytest.raises(ConfigError, match=r"^env\.entry_x=65\.0 is invalid"):  # an env.* key a level cannot apply
        validate(compose("task=offsets", "env.entry_x=65"))
    validate(compose("task=offsets", "env.window_size=30"))
    with pytest.raises(ConfigError, match=r"^task\.train\.wind=0\.1 is invalid"):  # a task.* key paper ignores
        validate(compose("task=paper", "task.train.wind=0.1"))


def test_a_short_training_run_on_a_level_then_its_evaluation_on_either_ranges(compose, tmp_path):
    """End to end on the task family: train the SNN on `full` for two batches, then evaluate its checkpoint on
    the held-out and the training ranges (as uav-snn-eval ranges=...), the planner and random beside it."""
    import json

    from uav_snn_rl.cli.train import run
    from uav_snn_rl.envs import EnvSpec
    from uav_snn_rl.evaluation.run import evaluate_run

    cfg = compose(
        "experiment=fast",
        "task=full",
        "collector.num_envs=8",
        "collector.frames_per_batch=128",
        "algorithm.minibatch_size=64",
        "train.max_frames=256",
        "train.eval_every=1",
        "logger=csv",
        "train.progress=false",
        "train.report=true",
    )
    run(cfg, str(tmp_path))
    results = json.loads((tmp_path / "eval.json").read_text())
    assert results["task"] == "full" and results["ranges"] == "heldout"
    assert set(results["events"]) == {"success", "missed_window", "out_of_bounds", "timeout", "hit_wall"}
    assert results["baselines"]["pd"]["success_rate"] > 0.8
    assert (tmp_path / "figures" / "trajectories_3d.png").exists()
    final = str(tmp_path / "checkpoints" / "final.pt")
    train = evaluate_run(
        tmp_path / "train_ranges",
        checkpoint=final,
        spec=EnvSpec.from_checkpoint(final, ranges="train"),
        episodes=16,
        baselines=False,
    )
    assert train["task"] == "full" and train["ranges"] == "train" and train["episodes"] == 16
    with pytest.raises(ValueError, match="trained on task='full'"):
        evaluate_run(tmp_path / "x", checkpoint=final, spec=EnvSpec(task="paper"), episodes=4)
    with pytest.raises(ValueError, match="trained on task='full'"):
        EnvSpec.from_checkpoint(final, task="paper")


def test_the_curriculum_size_scales_sizes_up_and_offsets_down():
    env = UAVTaskEnv(num_envs=2048, task="offsets", seed=0)
    env.set_window_size(60.0)  # the paper curriculum's first size: 3x the level's openings
    env.reset()
    big = env.layout
    env.set_window_size(20.0)
    env.reset()
    own = env.layout
    assert 2.8 < float(big.half.mean() / own.half.mean()) < 3.2
    off = lambda lay: float((lay.center - 50.0).abs().mean())  # noqa: E731
    assert 2.8 < off(own) / off(big) < 3.2


@pytest.mark.slow
def test_the_compiled_family_step_is_the_eager_one_bit_for_bit():
    """compile_transition=True (a one-time compile of tens of seconds) gives the same episodes."""
    eager, compiled = (UAVTaskEnv(num_envs=32, task="full", seed=1, compile_transition=c) for c in (False, True))
    eager.reset(), compiled.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(40):
        a = torch.rand(32, 3, generator=gen) - 0.3
        oe, oc = eager.step_outputs(a), compiled.step_outputs(a)
        for k in ("state", "reward", "event", "done", "features"):
            assert torch.equal(oe[k], oc[k]), k


def test_a_saved_family_env_state_continues_exactly():
    """Checkpoints hold the running layouts, wind, gust, delay queue and RNG: a restored env flies on the same."""
    a = UAVTaskEnv(num_envs=16, task="full", seed=3)
    b = UAVTaskEnv(num_envs=16, task="full", seed=99)
    a.reset(), b.reset()
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(16, 3, generator=gen) - 0.3 for _ in range(60)]
    for act in actions[:10]:
        a.step_outputs(act)
    b.set_task_state(a.get_task_state())
    for act in actions[10:]:
        oa, ob = a.step_outputs(act), b.step_outputs(act)
        for k in ("state", "reward", "event", "features"):
            assert torch.equal(oa[k], ob[k]), k
        if bool(oa["done"].any()):  # new episodes draw the same layouts from the restored generator
            m = oa["done"].squeeze(-1)
            from tensordict import TensorDict

            ra, rb = (e._reset(TensorDict({"_reset": m.unsqueeze(-1)}, [16])) for e in (a, b))
            assert torch.equal(ra["features"], rb["features"])


def test_uav_snn_eval_takes_a_level_and_its_ranges(tmp_path):
    import json
    import subprocess
    import sys

    args = ["policy=pd", "task=corridor", "ranges=train", "episodes=16", "progress=false", f"hydra.run.dir={tmp_path}"]
    done = subprocess.run([sys.executable, "-m", "uav_snn_rl.cli.evaluate", *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads((tmp_path / "eval.json").read_text())
    assert (results["task"], results["ranges"], results["episodes"]) == ("corridor", "train", 16)
    assert "hit_wall" in done.stdout


def test_gymnasium_reset_can_start_a_level_from_a_given_state():
    env = gym.make("UAVWindow-v0", task="offsets")
    _, info = env.reset(seed=0, options={"state": [20.0, 45.0, 55.0, 1.0, 0.0, 0.0]})
    assert info["state"].tolist() == [20.0, 45.0, 55.0, 1.0, 0.0, 0.0]
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["state"][0] == pytest.approx(20.5) and info["steps"] == 1
    with pytest.raises(ValueError, match="options\\['state'\\]"):
        env.reset(options={"state": [1.0, 2.0]})


def test_the_drawn_walls_are_the_env_walls_of_the_reference():
    from uav_snn_rl.envs.render import corridor_walls

    track = [
        _plane(60, (45, 50, 20, 16)),
        _plane(72, (55, 48, 14, 20), (30, 60, 8, 8), walls=["left", "bottom"]),
        _plane(84, (50, 50, 20, 20), walls=["right", "top"]),
    ]
    drawn = {(x1, side): pos for _, x1, side, pos in corridor_walls(track)}
    sides = ("left", "right", "top", "bottom")
    expected = {(track[k]["x"], s): b for k in (1, 2) for s, b in zip(sides, ref_walls(track, k)) if math.isfinite(b)}
    assert drawn.keys() == expected.keys() and all(drawn[k] == pytest.approx(v) for k, v in expected.items())


def _last_step_pass(env_kwargs):
    """Fly the drift case: planes at 60/70/80, a 20 x 20 opening at (50, 50), 8 steps, from x = 59 at 0.25
    forward with zero actions: step 8 ends at x = 60, inside the first opening."""
    env = gym.make("UAVWindow-v0", max_steps=8, **env_kwargs)
    env.reset(seed=0, options={"state": [59.0, 50.0, 50.0, 0.25, 0.0, 0.0]})
    rewards = []
    for _ in range(8):
        _, r, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        rewards.append(r)
    return term, trunc, info, rewards


def test_a_plane_passed_on_the_last_step_is_passed_window_in_both_envs_and_ends_as_a_timeout():
    # docs/task.md "Events": the step's event is passed_window (environment.md step 6, no timeout penalty);
    # the episode's ending event (the TorchRL env's `event` on a done step) is timeout
    paper_track = [_plane(x, (50, 50, 20, 20)) for x in (60, 70, 80)]
    family = _last_step_pass({"task": {"name": "fixed", "num_planes": 3, "track": paper_track}})
    paper = _last_step_pass({})
    for term, trunc, info, _ in (family, paper):
        assert (term, trunc) == (False, True)
        assert D.EVENT_NAMES[int(info["event"])] == "passed_window" and info["passed_windows"] == 1
        assert not info["success"]
    assert family[3] == pytest.approx(paper[3], abs=1e-5)
    env = UAVTaskEnv(num_envs=1, task=_fixed_task(paper_track), seed=0, max_steps=8)
    env.reset_all(state=torch.tensor([[59.0, 50.0, 50.0, 0.25, 0.0, 0.0]]))
    for _ in range(8):
        out = env.step_outputs(torch.zeros(1, 3))
    assert D.EVENT_NAMES[int(out["event"])] == "timeout" and bool(out["truncated"])


def test_env_window_rewards_apply_to_a_level_as_to_the_paper_task():
    # gym.make("UAVWindow-v0", task=..., window_rewards=...) was accepted and ignored by the family env
    paper_track = [_plane(x, (50, 50, 20, 20)) for x in (60, 70, 80)]
    rewards = {"window_rewards": (1.0, 2.0, 3.0)}
    family = _last_step_pass({"task": {"name": "fixed", "num_planes": 3, "track": paper_track}, **rewards})
    paper = _last_step_pass(rewards)
    default = _last_step_pass({})
    assert family[3][-1] == pytest.approx(paper[3][-1], abs=1e-5)
    assert paper[3][-1] == pytest.approx(default[3][-1] - 39.0, abs=1e-4)


@pytest.mark.parametrize(
    "task, override, key",
    [
        ("offsets", {"entry_x": 65.0}, "env.entry_x"),
        ("offsets", {"corridor_length": 12.0}, "env.corridor_length"),
        ("offsets", {"box": 120.0}, "env.box"),
        ({"name": "four", "num_planes": 4}, {"window_rewards": (1.0, 2.0, 3.0)}, "env.window_rewards"),
        ({"name": "own", "window_rewards": [5.0, 6.0, 7.0]}, {"window_rewards": (1.0, 2.0, 3.0)}, "env.window_rewards"),
    ],
)
def test_env_keys_a_level_cannot_apply_are_refused_in_one_line(task, override, key):
    with pytest.raises(ValueError, match=f"^{key}=.* is invalid: must be"):
        UAVTaskEnv(num_envs=1, task=task, **override)
    with pytest.raises(ValueError, match=f"^{key}="):
        gym.make("UAVWindow-v0", task=task, **override)


@pytest.mark.parametrize(
    "override, key",
    [
        ({"train": {"wind": 0.1}}, "task.train.wind"),
        ({"observe_next": True}, "task.observe_next"),
        ({"window_rewards": [1.0, 2.0, 3.0]}, "task.window_rewards"),
        ({"max_openings": 1}, "task.max_openings"),
    ],
)
def test_task_keys_the_paper_task_does_not_read_are_refused(override, key):
    with pytest.raises(ValueError, match=f"^{key}=.* is invalid: must be .* with task.name=paper"):
        task_from({"name": "paper", **override})


def test_the_body_is_a_part_and_an_unknown_body_is_refused_in_one_line():
    assert UAVWindowEnv(num_envs=1).body is D.POINT_MASS and make_env(task="offsets").base_env.body is D.POINT_MASS
    for make in (lambda: UAVWindowEnv(num_envs=1, body="blimp"), lambda: UAVTaskEnv(body="blimp")):
        with pytest.raises(ValueError, match="^body='blimp' is invalid: must be one of point_mass, quadrotor, x500$"):
            make()
    for task in (None, "offsets"):
        with pytest.raises(ValueError, match="^body='blimp' is invalid"):
            gym.make("UAVWindow-v0", task=task, body="blimp")


def test_a_fixed_track_is_not_scaled_by_the_curriculum_and_another_size_is_refused():
    track = [_plane(x, (45, 55, 16, 18)) for x in (60, 72, 84)]
    env = UAVTaskEnv(num_envs=2, task=_fixed_task(track), seed=0)
    env.reset()
    assert layout_as_track(env.layout, 1) == [{**p, "openings": [dict(o) for o in p["openings"]]} for p in track]
    with pytest.raises(ValueError, match="must be 20 with task.track"):
        env.set_window_size(60.0)
    with pytest.raises(ValueError, match="must be 20 with task.track"):
        UAVTaskEnv(num_envs=1, task=_fixed_task(track), window_size=40.0)


def _fly_track(track, start, action, steps, **kw):
    env = UAVTaskEnv(num_envs=1, task=_fixed_task(track), seed=0, **kw)
    env.reset_all(state=torch.tensor([start]))
    outs = []
    for _ in range(steps):
        outs.append(env.step_outputs(torch.tensor([action])))
        if bool(outs[-1]["done"]):
            break
    return outs


def test_stated_a_single_plane_pays_150_then_200():
    assert stage_rewards(_fixed_task([_plane(60, (50, 50, 20, 20))])) == (150.0,)
    out = _fly_track([_plane(60, (50, 50, 20, 20))], [59.0, 50.0, 50.0, 2.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1)[-1]
    assert D.EVENT_NAMES[int(out["event"])] == "success" and float(out["reward"]) > 349.0


def test_stated_planes_closer_than_one_step_leave_the_second_behind():
    track = [_plane(60, (50, 50, 20, 20)), _plane(60.5, (50, 50, 20, 20)), _plane(80, (50, 50, 20, 20))]
    outs = _fly_track(track, [59.5, 50.0, 50.0, 3.0, 0.0, 0.0], [0.0, 0.0, 0.0], 60)
    assert int(outs[0]["passed_windows"]) == 1 and float(outs[0]["target_x"]) == 60.5  # plane 1 passed, 2 jumped
    assert all(int(o["passed_windows"]) == 1 for o in outs)  # never crossed: it is behind the UAV
    assert D.EVENT_NAMES[int(outs[-1]["event"])] == "out_of_bounds"


def test_stated_a_corridor_is_by_target_index_so_its_walls_hold_behind_the_passed_plane():
    track = [_plane(60, (50, 50, 20, 20)), _plane(70, (50, 50, 20, 20), walls=["left"]), _plane(80, (50, 50, 20, 20))]
    # pass plane 1, then fly back behind it and drift left (+y) beyond the wall at y = 60
    outs = _fly_track(track, [59.9, 50.0, 50.0, 1.0, 0.0, 0.0], [-0.7, 0.7, 0.0], 40)
    assert int(outs[0]["passed_windows"]) == 1
    last = outs[-1]
    assert D.EVENT_NAMES[int(last["event"])] == "hit_wall" and float(last["state"][0, 0]) < 60.0
