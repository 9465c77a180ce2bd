"""The batched TorchRL env, its transforms and ``make_env``: specs, resets, seeding, window sizes, inputs."""

from __future__ import annotations

import math
import re

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import check_env_specs, step_mdp

from uav_snn_rl.envs import TaskObservationNorm, TaskParams, UAVWindowEnv, make_env

PLANES = (60.0, 70.0, 80.0)


def spec_observation(state: torch.Tensor, target_x: torch.Tensor) -> torch.Tensor:
    """The spec's formula, written out in float64: [(xt-x)/100, (y-50)/100, (z-50)/100, v/3], clip, non-finite->0."""
    s = state.to(torch.float64)
    xt = target_x.to(torch.float64).reshape(s.shape[:-1])
    cols = [
        (xt - s[..., 0]) / 100,
        (s[..., 1] - 50) / 100,
        (s[..., 2] - 50) / 100,
        s[..., 3] / 3.0,
        s[..., 4] / 3.0,
        s[..., 5] / 3.0,
    ]
    out = []
    for c in cols:
        c = torch.where(torch.isfinite(c), c, torch.zeros_like(c))
        out.append(c.clamp(-5.0, 5.0))
    return torch.stack(out, -1)


def set_states(env: UAVWindowEnv, states, steps=None) -> None:
    saved = env.get_task_state()
    ts = saved["task_state"]
    st = torch.as_tensor(states, dtype=torch.float32)
    ts["pos"][:] = st[:, :3]
    ts["vel"][:] = st[:, 3:]
    ts["target"].zero_()
    ts["passed"].zero_()
    ts["steps"][:] = 0 if steps is None else torch.as_tensor(steps)
    env.set_task_state(saved)


def action_td(a) -> TensorDict:
    a = torch.as_tensor(a, dtype=torch.float32)
    return TensorDict({"action": a}, batch_size=a.shape[:1])


# ------------------------------------------------------------------------------------------------
# 1. specs
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("num_envs", [1, 64])
def test_check_env_specs_raw(num_envs):
    env = UAVWindowEnv(num_envs=num_envs, seed=0)
    check_env_specs(env)
    assert env.batch_size == torch.Size([num_envs])
    assert env.action_spec.shape == (num_envs, 3)
    assert isinstance(env.action_spec, Bounded)
    assert torch.all(env.action_spec.space.high == 0.7) and torch.all(env.action_spec.space.low == -0.7)


@pytest.mark.parametrize("num_envs", [1, 64])
def test_check_env_specs_make_env(num_envs):
    env = make_env(num_envs=num_envs, seed=0)
    check_env_specs(env)
    # the raw action u: bounded where tanh still moves in float32, and its bounds squash onto the env's range
    spec = env.action_spec
    assert isinstance(spec, Bounded) and spec.shape == (num_envs, 3)
    limit = spec.space.high[0, 0]
    assert torch.all(spec.space.high == limit) and torch.all(spec.space.low == -limit) and 8 < limit < 9
    squashed = env.transform[-1].squash(spec.space.high)
    assert torch.all(squashed <= 0.7) and torch.all(squashed > 0.7 * (1 - 2 * torch.finfo(torch.float32).eps))
    obs_spec = env.observation_spec["observation"]
    assert obs_spec.shape == (num_envs, 6)
    assert torch.all(obs_spec.space.low == -5.0) and torch.all(obs_spec.space.high == 5.0)


def test_rollout_make_env_autoreset_runs_past_episode_end():
    # short episodes (max_steps=5) force automatic partial resets inside a rollout
    env = make_env(num_envs=4, seed=0, max_steps=5)
    td = env.rollout(12, break_when_any_done=False)
    assert td.shape == (4, 12)
    trunc = td["next", "truncated"].squeeze(-1)
    assert trunc[:, 4].all() and trunc[:, 9].all() and not trunc[:, :4].any()
    assert (td["step_count"].squeeze(-1)[:, 5] == 0).all()
    assert torch.all(td["next", "observation"].abs() <= 5.0)


# ------------------------------------------------------------------------------------------------
# 4. resets, seeding, window sizes
# ------------------------------------------------------------------------------------------------


def test_reset_distribution():
    env = UAVWindowEnv(num_envs=4096, seed=3)
    td = env.reset()
    s = td["state"]
    assert torch.all(s[:, 0] == 30.0)
    assert s[:, 1].mean().item() == pytest.approx(50.0, abs=0.5)
    assert s[:, 2].mean().item() == pytest.approx(50.0, abs=0.5)
    assert s[:, 1].std().item() == pytest.approx(5.0, rel=0.1)
    assert s[:, 2].std().item() == pytest.approx(5.0, rel=0.1)
    for k in (3, 4, 5):
        assert s[:, k].std().item() == pytest.approx(0.1, rel=0.1)
        assert abs(s[:, k].mean().item()) < 0.01
    assert torch.all(td["target_x"] == 60.0)
    assert torch.all(td["passed_windows"] == 0) and torch.all(td["step_count"] == 0)
    assert not td["done"].any()
    assert torch.all(td["window_size"] == 20.0)


def test_reset_position_clipped_into_box():
    env = UAVWindowEnv(num_envs=2048, seed=0, start_pos_std=100.0)
    s = env.reset()["state"]
    assert torch.all((s[:, 1:3] >= 0.0) & (s[:, 1:3] <= 100.0))
    assert (s[:, 1:3] == 0.0).any() and (s[:, 1:3] == 100.0).any()


def test_partial_reset_keeps_other_rows_exactly():
    env = UAVWindowEnv(num_envs=6, seed=0)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(4):
        td["action"] = torch.randn(6, 3, generator=g)
        td = step_mdp(env.step(td))
    before = env.get_task_state()
    mask = torch.tensor([True, False, True, False, False, True])
    td["_reset"] = mask.unsqueeze(-1)
    prev = td.clone()
    out = env.reset(td)
    after = env.get_task_state()
    keep = ~mask
    for k, v in before["task_state"].items():
        assert torch.equal(after["task_state"][k][keep], v[keep]), k
    assert torch.equal(after["episode_reward"][keep], before["episode_reward"][keep])
    assert torch.equal(out["state"][keep], prev["state"][keep])
    assert torch.all(out["step_count"][keep] == 4)
    # reset rows start fresh episodes
    assert torch.all(out["step_count"][mask] == 0)
    assert torch.all(out["state"][mask][:, 0] == 30.0)
    assert torch.all(after["episode_reward"][mask] == 0.0)
    assert not torch.equal(out["state"][mask], prev["state"][mask])
    # and the kept rows continue exactly where they were: step them next to a copy of their old state
    copy = UAVWindowEnv(num_envs=6, seed=0)
    copy.set_task_state(before)
    a = torch.randn(6, 3, generator=g)
    n1 = env.step(action_td(a))["next"]
    n2 = copy.step(action_td(a))["next"]
    assert torch.equal(n1["state"][keep], n2["state"][keep])
    assert torch.equal(n1["reward"][keep], n2["reward"][keep])


def test_seeding():
    a = UAVWindowEnv(num_envs=8, seed=7).reset()["state"]
    b = UAVWindowEnv(num_envs=8, seed=7).reset()["state"]
    c = UAVWindowEnv(num_envs=8, seed=8).reset()["state"]
    assert torch.equal(a, b)
    assert not torch.equal(a[:, 1:], c[:, 1:])
    env = UAVWindowEnv(num_envs=8, seed=1)
    first = env.reset()["state"]
    second = env.reset()["state"]
    assert not torch.equal(first, second)  # consecutive resets draw new starts
    env.set_seed(7)
    assert torch.equal(env.reset()["state"], a)
    m = make_env(num_envs=8, seed=7).reset()
    assert torch.equal(m["state"], a)


def test_set_window_size_applies_at_next_reset():
    env = UAVWindowEnv(num_envs=4, seed=0, window_size=20.0)
    td = env.reset()
    assert torch.all(td["window_size"] == 20.0)
    env.set_window_size(40.0, env_ids=torch.tensor([1, 3]))
    assert env.next_window_size[:, 0].tolist() == [20.0, 40.0, 20.0, 40.0]
    td = env.reset()
    assert td["window_size"].tolist() == [[20.0, 20.0], [40.0, 40.0], [20.0, 20.0], [40.0, 40.0]]
    # bool mask, then a partial reset: the reset row starts with its new size
    env.set_window_size(55.0, env_ids=torch.tensor([True, True, False, False]))
    assert env.next_window_size[:, 0].tolist() == [55.0, 55.0, 20.0, 40.0]
    td = step_mdp(env.step(td.set("action", torch.zeros(4, 3))))
    td["_reset"] = torch.tensor([[False], [True], [False], [False]])
    out = env.reset(td)
    assert out["window_size"][1].tolist() == [55.0, 55.0]
    assert out["window_size"][2:, 0].tolist() == [20.0, 40.0]
    # the opening is used by the dynamics: y' = 65 is inside a 40-wide window, outside a 20-wide one
    env.set_window_size(torch.tensor([[20.0, 20.0], [40.0, 40.0], [20.0, 20.0], [40.0, 40.0]]))
    env.reset()
    set_states(env, [[59.5, 64.5, 50, 1.0, 1.0, 0]] * 4)
    nxt = env.step(action_td(torch.zeros(4, 3)))["next"]
    assert nxt["passed_windows"].squeeze(-1).tolist() == [0, 1, 0, 1]
    assert nxt["terminated"].squeeze(-1).tolist() == [True, False, True, False]


def test_set_window_size_does_not_change_running_episodes():
    """set_window_size sets the size of the *next* episode; the running ones keep their openings.

    Fails: after a full reset the running episodes' window tensor IS the env's ``_next_window`` buffer
    (``dynamics.reset_state`` returns ``window.to(torch.float32)``, a no-op alias, and ``_reset`` stores it),
    and ``set_window_size`` writes into that buffer in place.
    """
    env = UAVWindowEnv(num_envs=4, seed=0, window_size=20.0)
    env.reset()
    env.set_window_size(40.0, env_ids=torch.tensor([1, 3]))
    nxt = env.step(action_td(torch.zeros(4, 3)))["next"]
    assert nxt["window_size"][:, 0].tolist() == [20.0, 20.0, 20.0, 20.0]
    assert torch.all(env.get_task_state()["task_state"]["window"] == 20.0)


def test_set_window_size_mid_episode_does_not_change_window_logic():
    # from the seed-0 start (y0 = 57.70) this flight crosses plane 60 at y' = 61.67 on step 25:
    # outside a 20-wide opening (|y'-50| = 11.67 > 10), inside a 40-wide one.
    def fly(set_next_size: bool):
        env = UAVWindowEnv(num_envs=1, seed=0, window_size=20.0)
        env.reset()
        if set_next_size:
            env.set_window_size(40.0)  # meant for the NEXT episode
        for _ in range(60):
            nxt = env.step(action_td([[0.7, 0.04, 0.0]]))["next"]
            if nxt["done"].any() or nxt["passed_windows"].item() > 0:
                return nxt
        raise AssertionError("no crossing")

    control = fly(False)
    assert control["state"][0, 1].item() == pytest.approx(61.67, abs=0.01)
    assert control["event"].item() == 3 and control["terminated"].item()  # missed_window
    nxt = fly(True)
    assert nxt["event"].item() == 3 and nxt["terminated"].item(), (
        f"window changed mid-episode: window_size={nxt['window_size'].tolist()}, passed={nxt['passed_windows'].item()}"
    )


def test_window_size_per_row_tensor():
    env = UAVWindowEnv(num_envs=3, seed=0)
    env.set_window_size(torch.tensor([[30.0, 40.0], [50.0, 50.0], [60.0, 20.0]]))
    assert env.reset()["window_size"].tolist() == [[30.0, 40.0], [50.0, 50.0], [60.0, 20.0]]
    env.set_window_size(100.0)  # the box size itself is allowed
    assert torch.all(env.reset()["window_size"] == 100.0)


# ------------------------------------------------------------------------------------------------
# 5. transforms
# ------------------------------------------------------------------------------------------------


def test_make_env_observation_is_the_spec_formula():
    env = make_env(num_envs=16, seed=0)
    td = env.reset()
    assert td["observation"].shape == (16, 6)
    torch.testing.assert_close(
        td["observation"].double(), spec_observation(td["state"], td["target_x"]), atol=1e-6, rtol=0
    )
    g = torch.Generator().manual_seed(5)
    for _ in range(30):
        u = 0.3 * torch.randn(16, 3, generator=g)
        u[:, 0] += 2.0  # mostly forward
        td["action"] = u
        td = env.step(td)
        nxt = td["next"]
        obs = nxt["observation"]
        assert torch.all(obs.abs() <= 5.0)
        torch.testing.assert_close(obs.double(), spec_observation(nxt["state"], nxt["target_x"]), atol=1e-6, rtol=0)
        td = step_mdp(td)
    # some rows passed a window, so the observation is relative to a later plane
    assert (td["target_x"] > 60.0).any()


def test_make_env_keeps_raw_action_and_squashes_it():
    env = make_env(num_envs=3, seed=0)
    td = env.reset()
    u = torch.tensor([[0.5, -1.0, 0.0], [3.0, 50.0, -50.0], [-0.2, 0.1, 2.0]])
    v0 = td["state"][:, 3:].clone()
    td["action"] = u.clone()
    out = env.step(td)
    assert torch.equal(out["action"], u)  # the raw action stays in the tensordict
    dv = out["next", "state"][:, 3:] - v0
    torch.testing.assert_close(dv, 0.7 * torch.tanh(u) * 0.5, atol=1e-6, rtol=0)
    # 0.7 * tanh(0.5) = 0.3236, well inside the env's own clip at 0.7
    assert dv[0, 0].item() == pytest.approx(0.7 * math.tanh(0.5) * 0.5, abs=1e-6)


def test_observation_norm_nonfinite_and_clip():
    p = TaskParams()
    t = TaskObservationNorm(p)
    nan, inf = float("nan"), float("inf")
    state = torch.tensor(
        [
            [nan, 50.0, 50.0, 0.0, inf, -inf],
            [30.0, nan, 60.0, 1.5, 0.0, nan],
            [-1000.0, 1000.0, -1000.0, 100.0, -100.0, 3.0],
            [65.0, 45.0, 52.0, -1.5, 0.3, -0.6],
        ]
    )
    target = torch.tensor([[60.0], [70.0], [60.0], [70.0]])
    td = t(TensorDict({"state": state, "target_x": target}, batch_size=[4]))
    obs = td["observation"]
    expected = torch.tensor(
        [
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.4, 0.0, 0.1, 0.5, 0.0, 0.0],
            [5.0, 5.0, -5.0, 5.0, -5.0, 1.0],
            [0.05, -0.05, 0.02, -0.5, 0.1, -0.2],
        ]
    )
    torch.testing.assert_close(obs, expected, atol=1e-6, rtol=0)
    torch.testing.assert_close(obs.double(), spec_observation(state, target), atol=1e-6, rtol=0)
    assert "state" in td.keys() and "target_x" in td.keys()  # the raw keys are kept


# ------------------------------------------------------------------------------------------------
# 6. bad input
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "action, pattern",
    [
        ([[float("nan"), 0.0, 0.0], [0.0, 0.0, 0.0]], "nan"),
        ([[0.0, 0.0, 0.0], [0.0, float("inf"), 0.0]], "inf"),
        ([[0.0, 0.0, 0.0], [0.0, 0.0, -float("inf")]], "-inf"),
    ],
)
def test_nonfinite_action_raises(action, pattern):
    env = UAVWindowEnv(num_envs=2, seed=0)
    env.reset()
    before = env.get_task_state()["task_state"]
    with pytest.raises(ValueError, match=pattern):
        env.step(action_td(action))
    after = env.get_task_state()["task_state"]
    assert all(torch.equal(before[k], after[k]) for k in before)  # state untouched


@pytest.mark.parametrize("shape", [(2, 4), (2, 2), (2, 3, 1)])
def test_wrong_action_shape_raises(shape):
    env = UAVWindowEnv(num_envs=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=re_shape(shape)):
        env.step(TensorDict({"action": torch.zeros(shape)}, batch_size=[2]))


def re_shape(shape):
    return re.escape(str(tuple(shape)))


def test_nan_action_through_make_env_raises():
    env = make_env(num_envs=2, seed=0)
    td = env.reset()
    td["action"] = torch.tensor([[0.0, float("nan"), 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="nan"):
        env.step(td)


@pytest.mark.parametrize("size", [100.5, 150.0, 0.0, -5.0])
def test_bad_window_size_raises(size):
    with pytest.raises(ValueError, match=re_num(size)):
        UAVWindowEnv(num_envs=2, window_size=size)
    env = UAVWindowEnv(num_envs=2, seed=0)
    with pytest.raises(ValueError, match=re_num(size)):
        env.set_window_size(size)
    with pytest.raises(ValueError, match=re_num(size)):
        env.set_window_size(size, env_ids=torch.tensor([1]))
    with pytest.raises(ValueError, match=re_num(size)):
        make_env(num_envs=2, window_size=size)
    assert torch.all(env.next_window_size == 20.0)


def re_num(x):
    return re.escape(repr(float(x)))


def test_nan_window_size_raises():
    env = UAVWindowEnv(num_envs=2, seed=0)
    with pytest.raises(ValueError, match="nan"):
        env.set_window_size(float("nan"))


@pytest.mark.parametrize(
    "overrides, name",
    [({"dt": 0.0}, "dt"), ({"dt": -0.1}, "dt"), ({"max_steps": -1}, "max_steps"), ({"v_max": 0.0}, "v_max")],
)
def test_bad_overrides_raise(overrides, name):
    value = next(iter(overrides.values()))
    with pytest.raises(ValueError, match=name + r".*" + re_val(value)):
        UAVWindowEnv(**overrides)
    with pytest.raises(ValueError, match=name + r".*" + re_val(value)):
        make_env(**overrides)


def re_val(v):
    return re.escape(repr(v))


def test_bad_num_envs():
    with pytest.raises(ValueError, match="num_envs"):
        UAVWindowEnv(num_envs=0)


def test_compiled_transition_and_reset_match_eager():
    from uav_snn_rl.envs import make_env

    gen = torch.Generator().manual_seed(0)
    actions = [torch.randn(4, 3, generator=gen) * 3 for _ in range(60)]
    out = []
    for compiled in (False, True):
        env = make_env(num_envs=4, window_size=8.0, seed=1, compile_transition=compiled)
        td = env.reset()
        rows = []
        for a in actions:  # big random actions: episodes end and rows reset along the way
            td["action"] = a
            step, td = env.step_and_maybe_reset(td)
            rows.append(step["next"].select("state", "reward", "done", "event", "passed_windows").clone())
        out.append(torch.stack(rows))
    assert bool(out[0]["done"].any())
    for key in ("done", "event", "passed_windows"):
        assert torch.equal(out[0][key], out[1][key]), key
    for key in ("state", "reward"):
        torch.testing.assert_close(out[0][key], out[1][key], rtol=1e-5, atol=1e-5)
