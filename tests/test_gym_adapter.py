"""The gymnasium adapter ``UAVWindow-v0``: env checker, options, errors, and equality with the TorchRL env."""

from __future__ import annotations

import importlib.util
import json
import re
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import EVENT_NAMES, TaskParams, UAVWindowEnv, make_env
from uav_snn_rl.envs import dynamics as D


def make(**kwargs):
    return gymnasium.make("UAVWindow-v0", **kwargs).unwrapped


# ------------------------------------------------------------------------------------------------
# 1. gymnasium's checker
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("normalize_obs", [False, True])
def test_check_env(normalize_obs):
    env = make(window_size=20.0, normalize_obs=normalize_obs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures
        check_env(env, skip_render_check=True)


def test_check_env_with_rgb_array_render():
    env = make(render_mode="rgb_array", render_size=(96, 72))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] > 0


def test_registered_and_spaces():
    assert "UAVWindow-v0" in gymnasium.registry
    env = make()
    assert env.action_space.shape == (3,)
    np.testing.assert_array_equal(env.action_space.high, np.full(3, 0.7, dtype=np.float32))
    np.testing.assert_array_equal(env.observation_space.low, [0, 0, 0, -3, -3, -3])
    np.testing.assert_array_equal(env.observation_space.high, [100, 100, 100, 3, 3, 3])
    norm = make(normalize_obs=True)
    assert norm.observation_space.shape == (6,)
    assert np.all(norm.observation_space.low == -5.0) and np.all(norm.observation_space.high == 5.0)


def test_reset_distribution_and_seed():
    env = make()
    starts = np.array([env.reset(seed=1000 + i)[0] for i in range(300)])
    assert np.all(starts[:, 0] == 30.0)
    assert abs(starts[:, 1].mean() - 50.0) < 1.0 and abs(starts[:, 1].std() - 5.0) < 0.8
    assert abs(starts[:, 3:].std() - 0.1) < 0.02
    a, info = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    d, _ = env.reset()  # continues the seeded stream: a new start
    assert not np.array_equal(d, b)
    state = info.pop("state")
    assert info == {"passed_windows": 0, "event": 0, "window_size": 20.0, "steps": 0, "success": False}
    assert [type(v) for v in info.values()] == [np.int64, np.int64, np.float64, np.int64, np.bool_]  # TorchRL reads
    assert state.dtype == np.float32 and (state == a).all()  # the raw state: the observation itself here


def test_reset_options_state_and_window():
    env = make(window_size=20.0)
    obs, info = env.reset(options={"state": [40, 45, 55, 0.5, -0.5, 0.25], "window_size": 33.0})
    np.testing.assert_array_equal(obs, np.array([40, 45, 55, 0.5, -0.5, 0.25], dtype=np.float32))
    assert obs.dtype == np.float32
    assert info["window_size"] == 33.0
    _, r, *_ = env.step([0, 0, 0])
    # alignment uses w = 33: 0.3 - 0.1 * (5.25/16.5 + 5.125/16.5); centering 0.003*10.375; lateral twice
    align = 0.3 - 0.1 * (5.25 / 16.5 + 5.125 / 16.5)
    assert r == pytest.approx(-0.1 - 0.003 * 10.375 - 0.02 * 0.75 + 0.25 * 0.25 + align - 0.02 * 0.75, abs=1e-5)


def test_normalized_observation_is_spec_formula():
    env = make(normalize_obs=True)
    obs, _ = env.reset(options={"state": [59.5, 45, 58, 1.5, -0.6, 0.9]})
    np.testing.assert_allclose(obs, [0.005, -0.05, 0.08, 0.5, -0.2, 0.3], atol=1e-6)
    obs, _, _, _, info = env.step([0, 0, 0])
    # passed the first window: x' = 60.25, y' = 44.7, z' = 58.45; the target is now plane 70
    assert EVENT_NAMES[info["event"]] == "passed_window"
    np.testing.assert_allclose(obs, [(70 - 60.25) / 100, -0.053, 0.0845, 0.5, -0.2, 0.3], atol=1e-6)


def test_step_after_end_raises():
    env = make()
    env.reset(options={"state": [0.5, 50, 50, -3, 0, 0]})
    *_, term, _, info = env.step([-0.7, 0, 0])
    assert term and EVENT_NAMES[info["event"]] == "out_of_bounds" and info["success"].item() is False
    with pytest.raises(RuntimeError):
        env.step([0, 0, 0])


# ------------------------------------------------------------------------------------------------
# 6. bad input
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "action, pattern",
    [
        ([float("nan"), 0.0, 0.0], "nan"),
        ([0.0, float("inf"), 0.0], "inf"),
        ([0.0, 0.0, -float("inf")], "-inf"),
        ([0.0, 0.0, 0.0, 0.0], re.escape("(4,)")),
        ([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], re.escape("(2, 3)")),
        ([0.0, 0.0], re.escape("(2,)")),
    ],
)
def test_bad_action_raises(action, pattern):
    env = make()
    env.reset(options={"state": [30, 50, 50, 0, 0, 0]})
    with pytest.raises(ValueError, match=pattern):
        env.step(action)
    # the state is untouched and the episode can go on
    obs, *_ = env.step([0, 0, 0])
    np.testing.assert_array_equal(obs, np.array([30, 50, 50, 0, 0, 0], dtype=np.float32))


@pytest.mark.parametrize("size", [100.5, 150.0, 0.0, -5.0])
def test_bad_window_size_raises(size):
    pattern = re.escape(repr(float(size)))
    with pytest.raises(ValueError, match=pattern):
        gymnasium.make("UAVWindow-v0", window_size=size)
    env = make()
    with pytest.raises(ValueError, match=pattern):
        env.reset(options={"window_size": size})
    with pytest.raises(ValueError, match=pattern):
        env.reset(options={"state": [30, 50, 50, 0, 0, 0], "window_size": size})
    assert env.reset(options={"window_size": 100.0})[1]["window_size"] == 100.0  # the box size is allowed


@pytest.mark.parametrize(
    "overrides, pattern",
    [({"dt": 0.0}, r"dt.*0\.0"), ({"dt": -1.0}, r"dt.*-1\.0"), ({"max_steps": -3}, r"max_steps.*-3")],
)
def test_bad_overrides_raise(overrides, pattern):
    with pytest.raises(ValueError, match=pattern):
        gymnasium.make("UAVWindow-v0", **overrides)


def test_bad_state_option_raises():
    env = make()
    with pytest.raises(ValueError, match="state"):
        env.reset(options={"state": [30, 50, 50, 0, 0]})
    with pytest.raises(ValueError, match="nan"):
        env.reset(options={"state": [30, 50, float("nan"), 0, 0, 0]})
    with pytest.raises(ValueError, match="bogus"):
        env.reset(options={"bogus": 1})


# ------------------------------------------------------------------------------------------------
# 3. the TorchRL env and the gymnasium adapter give identical trajectories
# ------------------------------------------------------------------------------------------------


def set_states(env: UAVWindowEnv, states) -> None:
    saved = env.get_task_state()
    ts = saved["task_state"]
    st = torch.as_tensor(np.asarray(states, dtype=np.float32))
    ts["pos"][:] = st[:, :3]
    ts["vel"][:] = st[:, 3:]
    for k in ("target", "passed", "steps"):
        ts[k].zero_()
    env.set_task_state(saved)


def gym_event_as_torchrl(event, terminated, truncated):
    """The TorchRL env's ``event`` on a done step is the *ending* event: a timeout on which a window was
    passed ended by timeout; the gym adapter reports the step's event (``passed_window``)."""
    if truncated and event == "passed_window":
        return "timeout"
    return event


def random_case(rng, n_steps):
    start = [30.0, 50 + rng.normal(0, 5), 50 + rng.normal(0, 5), *rng.normal(0, 0.1, 3)]
    actions = rng.normal(0, 1.0, size=(n_steps, 3))  # often beyond the +-0.7 bound
    actions[:, 0] += 0.6
    return np.asarray(start, dtype=np.float32), actions.astype(np.float32)


def run_gym(start, actions, window=20.0, **overrides):
    env = gymnasium.make("UAVWindow-v0", **overrides)
    obs, _ = env.reset(options={"state": start.tolist(), "window_size": window})
    rows = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        rows.append((obs.copy(), r, term, trunc, EVENT_NAMES[info["event"]], info["passed_windows"], info["steps"]))
        if term or trunc:
            break
    return rows


@pytest.mark.parametrize("case_seed", [0, 1, 2, 3, 4])
def test_torchrl_single_env_matches_gym_exactly(case_seed):
    rng = np.random.default_rng(case_seed)
    start, actions = random_case(rng, 230)
    rows = run_gym(start, actions)
    env = UAVWindowEnv(num_envs=1, seed=0)
    env.reset()
    set_states(env, start[None])
    for i, (obs, r, term, trunc, event, passed, steps) in enumerate(rows):
        nxt = env.step(TensorDict({"action": torch.from_numpy(actions[i][None])}, batch_size=[1]))["next"]
        np.testing.assert_array_equal(nxt["state"][0].numpy(), obs)
        assert float(nxt["reward"][0, 0]) == r
        assert bool(nxt["terminated"][0, 0]) == term and bool(nxt["truncated"][0, 0]) == trunc
        assert bool(nxt["done"][0, 0]) == (term or trunc)
        code = int(nxt["event"][0, 0])
        assert EVENT_NAMES[code] == gym_event_as_torchrl(event, term, trunc)
        assert int(nxt["passed_windows"][0, 0]) == passed and int(nxt["step_count"][0, 0]) == steps


def test_torchrl_single_env_matches_gym_on_timeout():
    # tiny random actions around zero: the episode runs to the step limit (shortened to 80 on both sides)
    rng = np.random.default_rng(11)
    start = np.array([30, 50, 50, 0, 0, 0], dtype=np.float32)
    actions = (rng.normal(0, 0.02, size=(80, 3))).astype(np.float32)
    rows = run_gym(start, actions, max_steps=80)
    assert len(rows) == 80 and rows[-1][3] and rows[-1][4] == "timeout"
    env = UAVWindowEnv(num_envs=1, seed=0, max_steps=80)
    env.reset()
    set_states(env, start[None])
    total = 0.0
    for i, (obs, r, term, trunc, event, passed, steps) in enumerate(rows):
        nxt = env.step(TensorDict({"action": torch.from_numpy(actions[i][None])}, batch_size=[1]))["next"]
        np.testing.assert_array_equal(nxt["state"][0].numpy(), obs)
        assert float(nxt["reward"][0, 0]) == r
        assert (bool(nxt["terminated"][0, 0]), bool(nxt["truncated"][0, 0])) == (term, trunc)
        total += r
    assert EVENT_NAMES[int(nxt["event"][0, 0])] == "timeout"
    assert float(nxt["episode_reward"][0, 0]) == pytest.approx(total, abs=1e-3)


def test_torchrl_batch_of_8_matches_8_gym_runs():
    rng = np.random.default_rng(99)
    cases = [random_case(rng, 230) for _ in range(8)]
    windows = [20.0, 20.0, 30.0, 40.0, 60.0, 20.0, 25.0, 50.0]
    gym_rows = [run_gym(s, a, w) for (s, a), w in zip(cases, windows)]
    env = UAVWindowEnv(num_envs=8, seed=0)
    env.set_window_size(torch.tensor(windows))
    env.reset()
    set_states(env, np.stack([s for s, _ in cases]))
    actions = np.stack([a for _, a in cases], axis=1)  # [T, 8, 3]
    longest = max(len(r) for r in gym_rows)
    checked = 0
    for t in range(longest):
        nxt = env.step(TensorDict({"action": torch.from_numpy(actions[t])}, batch_size=[8]))["next"]
        for b in range(8):
            if t >= len(gym_rows[b]):
                continue  # that row's episode has ended: the batch keeps integrating it, nothing to compare
            obs, r, term, trunc, event, passed, _ = gym_rows[b][t]
            np.testing.assert_array_equal(nxt["state"][b].numpy(), obs)
            assert float(nxt["reward"][b, 0]) == r
            assert (bool(nxt["terminated"][b, 0]), bool(nxt["truncated"][b, 0])) == (term, trunc)
            code = int(nxt["event"][b, 0])
            assert EVENT_NAMES[code] == gym_event_as_torchrl(event, term, trunc)
            assert int(nxt["passed_windows"][b, 0]) == passed
            assert nxt["window_size"][b].tolist() == [windows[b], windows[b]]
            checked += 1
    assert checked == sum(len(r) for r in gym_rows)
    # the random cases cover more than one kind of ending
    endings = {rows[-1][4] for rows in gym_rows}
    assert len(endings) >= 2, endings


# ------------------------------------------------------------------------------------------------
# 4. the numpy adapter and the batched TorchRL env (make_env) bit for bit, over whole episodes, every ending
# ------------------------------------------------------------------------------------------------


def bits(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).view(np.uint32)


def forced(start, u_rows, n, window=20.0, **overrides):
    """A case: start state, ``n`` raw actions ``u`` (the env receives 0.7*tanh(u)), and env overrides."""
    u = np.zeros((n, 3), dtype=np.float32)
    for first, row in u_rows:
        u[first:] = row
    return {"start": np.asarray(start, dtype=np.float32), "u": u, "window": window, "overrides": overrides}


FORWARD = [(0, (3.0, 0.0, 0.0))]
CASES = {
    "success": (forced([30, 50, 50, 0, 0, 0], FORWARD, 60), "success"),
    "success_wide_offcentre": (forced([30, 62, 41, 0.05, -0.1, 0.1], FORWARD, 60, window=45.0), "success"),
    "missed_first": (forced([30, 62, 50, 0, 0, 0], FORWARD, 60), "missed_window"),
    "missed_second": (forced([30, 50, 50, 0, 0, 0], [*FORWARD, (21, (3.0, 3.0, -0.5))], 60), "missed_window"),
    "out_of_bounds_top": (forced([30, 50, 90, 0, 0, 1.0], [(0, (0.5, 0.2, 3.0))], 40), "out_of_bounds"),
    "out_of_bounds_back": (forced([0.5, 50, 50, -3, 0, 0], [(0, (-3.0, 0, 0))], 5), "out_of_bounds"),
    "timeout": (forced([30, 50, 50, 0.02, -0.03, 0.01], [(0, (0.0, 0.0, 0.0))], 230), "timeout"),
    # the first window is crossed on the very last step: gym says passed_window (truncated), TorchRL timeout
    "timeout_while_passing": (forced([30, 50, 50, 0, 0, 0], FORWARD, 40, max_steps=24), "passed_window"),
}


def set_base_state(env, start) -> None:
    saved = env.base_env.get_task_state()
    ts = saved["task_state"]
    ts["pos"][:] = torch.from_numpy(start[None, :3])
    ts["vel"][:] = torch.from_numpy(start[None, 3:])
    env.base_env.set_task_state(saved)


@pytest.mark.parametrize("name", list(CASES))
def test_adapter_bit_equal_to_torchrl_over_whole_episodes(name):
    case, ending = CASES[name]
    start, window, overrides = case["start"], case["window"], case["overrides"]
    raw_env = gymnasium.make("UAVWindow-v0", window_size=window, **overrides)
    norm_env = gymnasium.make("UAVWindow-v0", window_size=window, normalize_obs=True, **overrides)
    raw_env.reset(options={"state": start.tolist()})
    obs0, _ = norm_env.reset(options={"state": start.tolist()})
    plane0 = torch.tensor([TaskParams(**overrides).entry_x])
    assert (bits(obs0) == bits(D.observation_from_raw(torch.from_numpy(start)[None], plane0, TaskParams()))).all()
    env = make_env(num_envs=1, window_size=window, seed=0, **overrides)
    env.reset()
    set_base_state(env, start)
    total = 0.0
    for t, u in enumerate(torch.from_numpy(case["u"])):
        a = (env.transform[1].bound * torch.tanh(u)).numpy()  # what the TorchRL env receives
        obs, r, term, trunc, info = raw_env.step(a)
        nobs, nr, *_ = norm_env.step(a)
        nxt = env.step(TensorDict({"action": u[None]}, batch_size=[1]))["next"]
        assert (bits(obs) == bits(nxt["state"][0])).all(), t
        assert (bits(nobs) == bits(nxt["observation"][0])).all(), t
        assert bits(r) == bits(nxt["reward"][0, 0]) and r == nr == float(nxt["reward"][0, 0]), t
        assert (term, trunc) == (bool(nxt["terminated"][0, 0]), bool(nxt["truncated"][0, 0])), t
        code = int(nxt["event"][0, 0])
        assert EVENT_NAMES[code] == gym_event_as_torchrl(EVENT_NAMES[info["event"]], term, trunc), t
        assert info["passed_windows"] == int(nxt["passed_windows"][0, 0]) and info["steps"] == t + 1
        total += r
        if term or trunc:
            break
    assert term or trunc, "the case must end within its actions"
    assert EVENT_NAMES[info["event"]] == ending and info["success"] == (ending == "success")
    assert float(nxt["episode_reward"][0, 0]) == pytest.approx(total, abs=1e-3)


def test_every_ending_is_covered():
    assert {ending for _, ending in CASES.values()} >= {"success", "missed_window", "out_of_bounds", "timeout"}


def test_seeded_reset_is_the_torch_start_distribution_bit_for_bit():
    env = make(window_size=33.0)
    for seed in (0, 3, 12345):
        obs, _ = env.reset(seed=seed)
        gen = torch.Generator().manual_seed(seed)
        ref = D.reset_state(torch.full((1, 2), 33.0), env.params, gen)
        assert (bits(obs) == bits(torch.cat([ref.pos, ref.vel], -1)[0])).all()


def test_numpy_path_keeps_float32_and_int64():
    """NumPy's promotion rules would silently turn a float32 sum into float64: the numpy state never does."""
    env = make(normalize_obs=True)
    env.reset(seed=1)
    out = D.step(env._state, (np.float32(0.7), np.float32(-0.3), np.float32(0.2)), env.params)
    state = out.state
    assert all(type(v) is np.float32 for v in (*state.pos, *state.vel, *state.window, out.reward))
    assert all(type(v) is np.int64 for v in (state.target, state.passed, state.steps))
    assert all(type(v) is np.bool_ for v in (out.terminated, out.truncated))
    assert all(type(v) is np.float32 for v in D.normalized_observation(state, env.params))


def test_observation_of_non_finite_and_far_states_matches_torch():
    raws = np.array(
        [
            [np.nan, 50, 50, 0, 0, 0],
            [30, np.inf, -np.inf, 3, -3, 0],
            [1e9, -1e9, 50, 1e30, 0, -0.0],
            [60, 50, 50, 0, 0, 0],
        ],
        dtype=np.float32,
    )
    planes = np.array([60, 70, 80, 60], dtype=np.float32)
    ref = D.observation_from_raw(torch.from_numpy(raws), torch.from_numpy(planes), TaskParams())
    for raw, plane, expected in zip(raws, planes, ref):
        got = D.observation_from_raw(tuple(raw), plane, TaskParams())
        assert (bits(got) == bits(expected)).all(), (raw, got, expected)


# ------------------------------------------------------------------------------------------------
# 5. a real client: tools/sb3_ppo.py (Stable-Baselines3 is an optional extra)
# ------------------------------------------------------------------------------------------------


def load_sb3_tool():
    path = Path(__file__).resolve().parents[1] / "tools" / "sb3_ppo.py"
    spec = importlib.util.spec_from_file_location("sb3_ppo_tool", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sb3_tool_without_sb3_prints_the_install_line(monkeypatch, capsys):
    tool = load_sb3_tool()
    monkeypatch.setattr(tool.importlib.util, "find_spec", lambda name: None)
    assert tool.main(["--seeds", "0"]) == 1
    out = capsys.readouterr().err.strip().splitlines()
    assert out == [tool.INSTALL_HINT] and 'pip install "uav-snn-rl[sb3]"' in out[0]


def test_sb3_tool_rejects_bad_arguments():
    tool = load_sb3_tool()
    for argv in (["--eval-episodes", "0"], ["--target", "1.5"], ["--max-minutes", "0"]):
        with pytest.raises(SystemExit):
            tool.parse_args(argv)


def test_sb3_tool_trains_and_evaluates(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    tool = load_sb3_tool()
    out = tmp_path / "r.json"
    rc = tool.main(
        [
            "--seeds",
            "0",
            "--max-steps",
            "512",
            "--eval-every",
            "512",
            "--eval-episodes",
            "4",
            "--n-envs",
            "2",
            "--n-steps",
            "128",
            "--batch-size",
            "64",
            "--out",
            str(out),
        ]
    )
    assert rc in (0, 2)  # 2: the 95% target was not reached in 512 steps (expected)
    result = json.loads(out.read_text())["results"][0]
    assert result["seed"] == 0 and result["curve"][0]["env_steps"] == 512
    assert sum(result["curve"][0]["events"].values()) == 4
    assert "seed 0:" in capsys.readouterr().out
