"""Issue 26's levers on the env side: the relative observation and the mirror maps of a level's features."""

from __future__ import annotations

import pytest
import torch

from conf import load_task_yaml
from uav_snn_rl.envs import EnvSpec, layouts
from uav_snn_rl.envs import dynamics as D
from uav_snn_rl.envs.observations import MIRROR_AXES, feature_mirror, feature_scale, task_features
from uav_snn_rl.envs.tasks import feature_count, task_from
from uav_snn_rl.envs.torchrl_env import UAVWindowEnv


def _level(name: str, observation: str):
    return task_from({**load_task_yaml(name), "name": f"{name}_{observation}", "observation": observation})


def _mirror_layout(layout: layouts.Layout, axis: int, centre: float) -> layouts.Layout:
    """The layout reflected in y (axis 0) or z (axis 1) about ``centre``: centres reflected, the walls of the
    two sides exchanged and reflected."""
    center = layout.center.clone()
    center[..., axis] = 2 * centre - center[..., axis]
    walls = layout.walls.clone()
    hi, lo = 2 * axis, 2 * axis + 1  # (left, right) or (top, bottom): the max and min bound of that axis
    walls[..., hi], walls[..., lo] = 2 * centre - layout.walls[..., lo], 2 * centre - layout.walls[..., hi]
    return layout._replace(center=center, walls=walls)


def _flown_states(task, steps: int = 30, seed: int = 0):
    """States and layouts of a batch of episodes flown with random actions, step after step (walls included)."""
    env = UAVWindowEnv(num_envs=64, task=task, ranges="heldout", seed=seed)
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        action = (torch.rand((64, 3), generator=gen) * 2 - 1) * 0.7
        action[:, 0] = 0.7  # forward, so that episodes reach the corridors and their walls
        env.step_outputs(action)
        out.append((env._state, env.track.packed.clone(), env.geometry().walls))
    return env, out


@pytest.mark.parametrize("observation", ["absolute", "relative"])
@pytest.mark.parametrize("axis", MIRROR_AXES)
def test_the_mirror_maps_give_the_features_of_the_mirrored_flight(observation, axis):
    """Features of a mirrored state in the mirrored layout == the mirror map applied to the features: the map
    is checked against the env's own feature function, walls and the next plane included."""
    task = _level("full", observation)
    params = D.TaskParams()
    env, flown = _flown_states(task)
    sign, index = feature_mirror(task, axis)
    i = 1 if axis == "y" else 2
    centre = params.window_center_y if axis == "y" else params.window_center_z
    saw_walls = False
    for state, packed, walls in flown:
        layout = layouts.unpack(packed, task.max_openings)
        geo = layouts.LayoutGeometry(packed, task.max_openings, task, walls)
        mirrored = _mirror_layout(layout, i - 1, centre)
        mgeo = layouts.LayoutGeometry(layouts.pack(mirrored), task.max_openings, task, walls)
        pos, vel = state.pos.clone(), state.vel.clone()
        pos[:, i], vel[:, i] = 2 * centre - pos[:, i], -vel[:, i]
        mstate = state._replace(pos=pos, vel=vel)
        want = D.normalize_features(task_features(state, geo, task, params), feature_scale(task, params))
        got = D.normalize_features(task_features(mstate, mgeo, task, params), feature_scale(task, params))
        torch.testing.assert_close(got, want[..., index] * sign, rtol=1e-5, atol=1e-4)
        view = geo.view(state.target)
        saw_walls |= bool((torch.isfinite(view.walls).any(-1) & (state.target >= 1)).any())
    assert saw_walls and feature_count(task) == sign.shape[0]


def test_relative_features_are_what_docs_say_on_a_fixed_track():
    """One hand-computed case: 12 units before a 16 x 24 opening offset by (+4, -6), flying vx = 2."""
    track = [
        {"x": 60, "openings": [{"y": 54, "z": 44, "w": 16, "h": 24}]},
        {"x": 72, "openings": [{"y": 50, "z": 50, "w": 20, "h": 20, "shape": "ellipse"}]},
        {"x": 84, "openings": [{"y": 50, "z": 50, "w": 20, "h": 20}]},
    ]
    task = task_from({**load_task_yaml("offsets"), "name": "rel", "observation": "relative", "track": track})
    env = UAVWindowEnv(num_envs=1, task=task, seed=0)
    out = env.reset_all(state=[48.0, 50.0, 50.0, 2.0, 0.5, 0.0])
    f = out["features"][0]
    steps = 12.0 / (2.0 * 0.5)  # 12 units at 1 unit per step
    want = [12.0, steps, -4 / 8, 6 / 12, 2.0, 0.5, 0.0, 4 / (steps * 0.5), -6 / (steps * 0.5), 8.0, 12.0, 0.0]
    want += [3.0] * 4  # before the first plane: every side open (capped at 3 half sizes)
    gap = 12.0 / 1.0
    want += [gap, 0.0, 0.0, -4 / (gap * 0.5), 6 / (gap * 0.5), 10.0, 10.0, 1.0]
    torch.testing.assert_close(f, torch.tensor(want))


def test_an_unknown_observation_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"^task.observation='polar' is invalid: must be one of absolute, relative"):
        task_from({**load_task_yaml("offsets"), "observation": "polar"})
    with pytest.raises(ValueError, match=r"^task.observation='relative' is invalid: .* with task.name=paper"):
        task_from({"name": "paper", "observation": "relative"})


def test_failure_replay_flies_failed_layouts_again_and_only_those():
    """With replay_failed=1 every new episode after a failure flies a layout some episode failed on; the
    layouts entering the ring are exactly those of the rows that ended without success."""
    env = UAVWindowEnv(num_envs=32, task="offsets", seed=1, replay_failed=1.0, replay_size=64)
    env.reset()
    first = env.track.packed.clone()
    out = None
    for _ in range(40):  # flying straight at full speed misses most offset openings
        out = env.step_outputs(torch.tensor([[0.7, 0.0, 0.0]]).expand(32, 3))
        done = out["done"].squeeze(-1)
        if bool(done.any()):
            failed = done & ~out["success"].squeeze(-1)
            ended = env.track.packed[failed].clone()
            env._reset_rows(done)
            stored = env.track.replay.store[: env.track.replay.count]
            for layout in ended:  # every failed layout is in the ring
                assert bool((stored == layout).flatten(1).all(-1).any())
            for layout in env.track.packed[done]:  # every new episode flies a stored failure
                assert bool((stored == layout).flatten(1).all(-1).any())
    assert env.track.replay.count > 0 and not torch.equal(first, env.track.packed)


def test_failure_replay_draws_nothing_until_an_episode_fails_and_bad_values_are_refused():
    a = UAVWindowEnv(num_envs=8, task="offsets", seed=3, replay_failed=1.0)
    b = UAVWindowEnv(num_envs=8, task="offsets", seed=3)
    assert b.track.replay is None
    for env in (a, b):
        env.reset()
        env._reset_rows(torch.ones(8, dtype=torch.bool))
    assert torch.equal(a.track.packed, b.track.packed)
    with pytest.raises(ValueError, match=r"^replay_failed=0.5 is invalid: must be 0 on the paper track"):
        UAVWindowEnv(num_envs=1, replay_failed=0.5)


def test_edge_draws_stay_inside_the_training_ranges_and_favour_their_ends():
    """curriculum.edge_power: training layouts (and winds) drawn toward the training ranges' ends, never outside
    them; the probability draws (walls, shapes) and every held-out draw stay as they were."""
    n = 4096
    for level in ("offsets", "full"):
        task = task_from(level)
        uniform = UAVWindowEnv(num_envs=n, task=level, seed=5)
        edged = UAVWindowEnv(num_envs=n, task=level, seed=5, edge_power=0.3)
        lay, ref = edged.track.layout, uniform.track.layout
        tr = task.train
        for value, (lo, hi) in ((lay.center[..., 0, 0], tr.center_y), (lay.half[..., 0, 1] * 2, tr.height)):
            assert float(value.min()) >= lo and float(value.max()) <= hi
        gaps = lay.planes[:, 1:] - lay.planes[:, :-1]
        assert float(gaps.min()) >= tr.spacing[0] - 1e-4 and float(gaps.max()) <= tr.spacing[1] + 1e-4
        outer = lambda c: ((c - 50).abs() > 0.8 * (tr.center_y[1] - 50)).float().mean()  # noqa: E731
        # uniform: 20% of centres in the outer fifth of the range; power 0.3: 1 - 0.8^(1/0.3) = 52%
        assert float(outer(ref.center[..., 0, 0])) == pytest.approx(0.2, abs=0.03)
        assert float(outer(lay.center[..., 0, 0])) == pytest.approx(1 - 0.8 ** (1 / 0.3), abs=0.03)
        assert torch.equal(lay.ellipse, ref.ellipse) and torch.equal(lay.valid, ref.valid)
        assert torch.equal(torch.isfinite(lay.walls), torch.isfinite(ref.walls))
    uniform.reset()
    edged.reset()
    wind = edged.disturbances.wind  # full: the wind per axis in [-w, w], toward its ends
    assert float(wind.abs().max()) <= task.train.wind
    assert float((wind.abs() > 0.8 * task.train.wind).float().mean()) > 0.45
    for env in (uniform, edged):  # held out: the same uniform draws whatever the option
        env.set_ranges("heldout")
        env.reset()
    assert torch.equal(uniform.track.packed, edged.track.packed)
    assert torch.equal(uniform.disturbances.wind, edged.disturbances.wind)


def test_edge_draws_refuse_bad_powers_in_one_line(compose):
    from uav_snn_rl.training.config import ConfigError, validate

    spec = validate(compose("task=offsets", "curriculum.edge_power=0.3"))
    assert spec.training_options() == {"edge_power": 0.3}  # the training env's option; evaluations never get it
    assert spec.evaluation().training_options() == {}
    with pytest.raises(ConfigError, match=r"^curriculum\.edge_power=0\.0 is invalid: must be in \(0, 1\]"):
        validate(compose("task=offsets", "curriculum.edge_power=0"))
    with pytest.raises(ConfigError, match=r"^curriculum\.edge_power=0\.5 is invalid: must be 1 with task=paper"):
        validate(compose("task=paper", "curriculum.edge_power=0.5"))
    for bad in (0, -0.5, 1.5):
        with pytest.raises(ValueError, match=r"^edge_power=.* is invalid: must be in \(0, 1\]"):
            UAVWindowEnv(num_envs=1, task="offsets", edge_power=bad)
    with pytest.raises(ValueError, match=r"^edge_power=0.5 is invalid: must be 1 on the paper track"):
        UAVWindowEnv(num_envs=1, edge_power=0.5)


def test_lateral_demand_of_a_fixed_track_and_the_evaluations_success_by_it():
    """Planes at 60, 70, 85; openings 20 wide at y = 50, 72, 40 and z = 50: the move from plane 1 to 2 needs
    22 - 10 - 10 = 2 in y over 10 (0.2), from 2 to 3 needs 32 - 20 = 12 over 15 (0.8): the layout's demand is 0.8.
    A second opening on plane 3 at y = 75 overlaps plane 2's: that transition needs nothing, the demand 0.2."""
    from uav_snn_rl.evaluation import evaluate
    from uav_snn_rl.evaluation.evaluate import success_by_demand

    task = task_from("offsets")

    def track(third):
        o = lambda y: {"y": y, "z": 50, "w": 20, "h": 20}  # noqa: E731
        return [{"x": 60, "openings": [o(50)]}, {"x": 70, "openings": [o(72)]}, {"x": 85, "openings": third}]

    one = layouts.track_layout(track([{"y": 40, "z": 50, "w": 20, "h": 20}]), task, 2)
    assert layouts.lateral_demand(one).tolist() == pytest.approx([0.8, 0.8])
    two_task = task_from({**load_task_yaml("full"), "name": "two"})
    second = [{"y": 40, "z": 50, "w": 20, "h": 20}, {"y": 75, "z": 50, "w": 10, "h": 10}]
    two = layouts.track_layout(track(second), two_task, 1)
    assert layouts.lateral_demand(two).tolist() == pytest.approx([0.2])
    bins = success_by_demand(one, torch.tensor([True, False]))
    assert bins == [{"demand": [0.6, None], "episodes": 2, "success_rate": 0.5}]
    timed = success_by_demand(one, torch.tensor([True, False]), torch.tensor([50, 30]))
    assert timed[0]["mean_steps_success"] == 50.0  # the successful flights' length only

    out = evaluate("pd", EnvSpec(task="offsets", ranges="heldout"), episodes=64, trajectories=0)
    assert sum(b["episodes"] for b in out["success_by_demand"]) == 64
    assert all(b["success_rate"] == 1.0 for b in out["success_by_demand"])  # the planner flies every bin


def test_the_privileged_entry_is_the_true_state_the_whole_layout_wind_and_delay():
    """On `full` (sensor noise, wind, delay): the entry starts with the agent's features of the noise-free
    state, then per plane whether it is passed and each opening's offsets and sizes, then wind + gust and the
    delay; the env's specs hold and the critic's input is the observation followed by it."""
    from torchrl.envs.utils import check_env_specs

    from uav_snn_rl.envs import CRITIC_OBSERVATION, make_env
    from uav_snn_rl.envs.observations import privileged_count

    env = make_env(num_envs=16, task="full", seed=2, privileged=True)
    check_env_specs(env)
    td = env.rollout(6, break_when_any_done=False)
    base, task = env.base_env, env.base_env.task
    priv = td["next", "privileged"][:, -1]
    assert priv.shape[-1] == privileged_count(task)
    params = base.params
    true = D.normalize_features(task_features(base._state, base.geometry(), task, params), base.scale_vector)
    F = feature_count(task)
    torch.testing.assert_close(priv[:, :F], true)
    assert not torch.equal(td["next", "observation"][:, -1], true)  # the agent's view is noisy, the critic's is not
    K, M = task.num_planes, task.max_openings
    torch.testing.assert_close(priv[:, F : F + K], (torch.arange(K) < base._state.target[:, None]).float())
    layout = base.layout
    x0 = layout.planes[:, 0] - base._state.pos[:, 0]
    torch.testing.assert_close(priv[:, F + K], (x0 / params.box).clamp(-5, 5))  # plane 0, opening 0: x - x_uav
    wind = base.disturbances.wind + base.disturbances.gust
    torch.testing.assert_close(priv[:, -4:-1], wind / params.action_bound)
    torch.testing.assert_close(priv[:, -1], base.disturbances.delay.float() / 8)
    cat = td["next", CRITIC_OBSERVATION]
    torch.testing.assert_close(cat, torch.cat([td["next", "observation"], td["next", "privileged"]], -1))
    assert K * M * 6 + K + F + 4 == priv.shape[-1]


def test_mirrored_copies_mirror_observation_and_action_and_keep_log_prob_advantage_and_returns():
    from tensordict import TensorDict

    from uav_snn_rl.training.ppo import LOSS_KEYS
    from uav_snn_rl.training.symmetry import mirrors_of, with_mirrored_copies

    task = _level("full", "relative")
    n, F = 5, feature_count(task)
    gen = torch.Generator().manual_seed(0)
    flat = TensorDict(
        {
            "observation": torch.randn(n, F, generator=gen),
            "action": torch.randn(n, 3, generator=gen),
            "action_log_prob": torch.randn(n, generator=gen),
            "advantage": torch.randn(n, 1, generator=gen),
            "value_target": torch.randn(n, 1, generator=gen),
            "other": torch.zeros(n, 2),
        },
        batch_size=[n],
    )
    mirrors = mirrors_of(task, "yz")
    out = with_mirrored_copies(flat, mirrors, LOSS_KEYS)
    assert out.shape == (4 * n,) and set(out.keys()) == set(LOSS_KEYS)
    sy, iy = feature_mirror(task, "y")
    sz, iz = feature_mirror(task, "z")
    obs, act = flat["observation"], flat["action"]
    y_obs = obs[:, iy] * sy
    want_obs = [obs, y_obs, obs[:, iz] * sz, y_obs[:, iz] * sz]
    want_act = [act, act * torch.tensor([1, -1, 1]), act * torch.tensor([1, 1, -1]), act * torch.tensor([1, -1, -1])]
    for k in range(4):
        part = out[k * n : (k + 1) * n]
        torch.testing.assert_close(part["observation"], want_obs[k])
        torch.testing.assert_close(part["action"], want_act[k])
        for key in ("action_log_prob", "advantage", "value_target"):
            torch.testing.assert_close(part[key], flat[key])
    twice = [m(*m(obs, act)) for m in mirrors]  # each mirror is its own inverse
    for o, a in twice:
        torch.testing.assert_close(o, obs) and torch.testing.assert_close(a, act)
    assert with_mirrored_copies(flat, mirrors_of(task, "none"), LOSS_KEYS) is flat
