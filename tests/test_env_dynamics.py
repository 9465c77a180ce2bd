"""Task semantics (spec/environment.md) checked on hand-built trajectories.

Expectations come from ``ref_step`` below: a plain-Python float64 transcription of the spec's
"One step, in order" that does NOT use the package's dynamics. Every trajectory runs on both front
ends (the gymnasium adapter and the raw TorchRL env), which share the package's tensor dynamics.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
import torch
from tensordict import TensorDict

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import EVENT_NAMES, TaskParams, UAVWindowEnv, WindowCurriculum

# ------------------------------------------------------------------------------------------------
# Reference implementation of the spec (float64, plain Python)
# ------------------------------------------------------------------------------------------------

SPEC = dict(
    box=100.0,
    planes=(60.0, 70.0, 80.0),
    cy=50.0,
    cz=50.0,
    dt=0.5,
    v_max=3.0,
    a_max=0.7,
    max_steps=220,
    window_rewards=(40.0, 80.0, 150.0),
)


def _clip(v, lo, hi):
    return min(max(v, lo), hi)


class RefState:
    def __init__(self, vec, w=20.0, h=None, target=0, passed=0, steps=0):
        self.pos = [float(v) for v in vec[:3]]
        self.vel = [float(v) for v in vec[3:]]
        self.w = float(w)
        self.h = float(w if h is None else h)
        self.target = target
        self.passed = passed
        self.steps = steps

    def vec(self):
        return self.pos + self.vel


def ref_inside(y, z, w, h, P=SPEC):
    return abs(y - P["cy"]) <= w / 2 and abs(z - P["cz"]) <= h / 2


def ref_step(s: RefState, action, P=SPEC):
    """One spec step. Returns (new_state, reward, terms, terminated, truncated, event)."""
    x_prev = s.pos[0]
    steps = s.steps + 1
    # 1. clip the action, integrate
    a = [_clip(float(ai), -P["a_max"], P["a_max"]) for ai in action]
    v = [_clip(vi + ai * P["dt"], -P["v_max"], P["v_max"]) for vi, ai in zip(s.vel, a)]
    p = [pi + vi * P["dt"] for pi, vi in zip(s.pos, v)]
    terms = {"base": -0.1}  # 2.
    terminated = truncated = False
    event = None
    target, passed = s.target, s.passed
    oob = any(c < 0.0 or c > P["box"] for c in p)
    if oob:  # 3.
        terms["out_of_bounds"] = -50.0
        p = [_clip(c, 0.0, P["box"]) for c in p]
        terminated = True
        event = "out_of_bounds"
    else:
        # 4. environment terms
        terms["centering"] = -0.003 * (abs(p[1] - P["cy"]) + abs(p[2] - P["cz"]))
        terms["lateral"] = -0.02 * (abs(v[1]) + abs(v[2]))
        # 5. window logic
        passed_now = False
        xt = P["planes"][target]
        if x_prev < xt <= p[0]:
            if ref_inside(p[1], p[2], s.w, s.h, P):
                terms["window"] = P["window_rewards"][target]
                passed += 1
                target += 1
                passed_now = True
                if passed == 3:
                    terms["success"] = 200.0
                    terminated = True
                    event = "success"
                else:
                    event = "passed_window"
            else:
                terms["missed_window"] = -50.0
                terminated = True
                event = "missed_window"
        # 6. timeout
        if not terminated and steps >= P["max_steps"]:
            truncated = True
            if not passed_now:
                terms["timeout"] = -10.0
                event = "timeout"
    # 7. shaping
    xt2 = P["planes"][min(target, 2)]
    terms["progress"] = _clip(0.25 * (abs(xt2 - x_prev) - abs(xt2 - p[0])), -0.4, 0.4)
    terms["alignment"] = _clip(
        0.3 - 0.1 * (abs(p[1] - P["cy"]) / (s.w / 2) + abs(p[2] - P["cz"]) / (s.h / 2)), -0.3, 0.3
    )
    terms["stability"] = -0.02 * (abs(v[1]) + abs(v[2]))
    reach = max(1.5, P["dt"] * P["v_max"] + 0.5)
    terms["corridor"] = 0.1 if (abs(p[0] - xt2) <= reach and ref_inside(p[1], p[2], s.w, s.h, P)) else 0.0
    new = RefState(p + v, s.w, s.h, target, passed, steps)
    return new, sum(terms.values()), terms, terminated, truncated, event


# ------------------------------------------------------------------------------------------------
# The two front ends, behind one tiny interface
# ------------------------------------------------------------------------------------------------


class GymRunner:
    name = "gym"

    def __init__(self, **overrides):
        self.env = gymnasium.make("UAVWindow-v0", **overrides)

    def reset(self, state, window=20.0):
        obs, info = self.env.reset(options={"state": list(state), "window_size": window})
        assert info["event"] == 0 and info["steps"] == 0 and info["passed_windows"] == 0
        np.testing.assert_array_equal(obs, np.asarray(state, dtype=np.float32))
        return obs

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(np.asarray(action, dtype=np.float32))
        return dict(
            state=np.asarray(obs),
            reward=r,
            terminated=term,
            truncated=trunc,
            event=None if info["event"] == 0 else EVENT_NAMES[info["event"]],  # the runners' common form
            passed=info["passed_windows"],
            steps=info["steps"],
            info=info,
        )


class TorchRLRunner:
    name = "torchrl"

    def __init__(self, **overrides):
        self.env = UAVWindowEnv(num_envs=1, seed=0, **overrides)

    def reset(self, state, window=20.0, steps=0, target=0, passed=0):
        self.env.set_window_size(window)
        self.env.reset()
        saved = self.env.get_task_state()
        ts = saved["task_state"]
        assert int(ts["target"][0]) == 0 and int(ts["passed"][0]) == 0 and int(ts["steps"][0]) == 0
        assert ts["window"][0].tolist() == [window, window]
        ts["pos"][0] = torch.tensor(state[:3], dtype=torch.float32)
        ts["vel"][0] = torch.tensor(state[3:], dtype=torch.float32)
        ts["steps"][0] = steps
        ts["target"][0] = target
        ts["passed"][0] = passed
        self.env.set_task_state(saved)

    def step(self, action):
        td = TensorDict({"action": torch.tensor([action], dtype=torch.float32)}, batch_size=[1])
        nxt = self.env.step(td)["next"]
        code = int(nxt["event"][0, 0])
        return dict(
            state=nxt["state"][0].numpy(),
            reward=float(nxt["reward"][0, 0]),
            terminated=bool(nxt["terminated"][0, 0]),
            truncated=bool(nxt["truncated"][0, 0]),
            done=bool(nxt["done"][0, 0]),
            event=None if code == 0 else EVENT_NAMES[code],
            passed=int(nxt["passed_windows"][0, 0]),
            steps=int(nxt["step_count"][0, 0]),
            episode_reward=float(nxt["episode_reward"][0, 0]),
        )


RUNNERS = [GymRunner, TorchRLRunner]


@pytest.fixture(params=RUNNERS, ids=lambda r: r.name)
def runner_cls(request):
    return request.param


def run_episode(runner, ref, policy, max_len=400, step_tol=1e-4, state_tol=1e-4):
    """Step env and reference side by side until done; compare every step. Returns the list of records."""
    records = []
    for _ in range(max_len):
        action = policy(ref, records)
        out = runner.step(action)
        ref, r_ref, terms, term, trunc, event = ref_step(ref, action)
        np.testing.assert_allclose(out["state"], ref.vec(), atol=state_tol, rtol=0)
        assert out["reward"] == pytest.approx(r_ref, abs=step_tol), (len(records), terms)
        assert (out["terminated"], out["truncated"]) == (term, trunc), (len(records), terms)
        assert out["passed"] == ref.passed and out["steps"] == ref.steps
        records.append(dict(out=out, ref_reward=r_ref, terms=terms, ref_event=event))
        if term or trunc:
            return records
    raise AssertionError("episode did not end")


def forward(ref, records):
    return [0.7, 0.0, 0.0]


def zero(ref, records):
    return [0.0, 0.0, 0.0]


# ------------------------------------------------------------------------------------------------
# Sanity of the reference itself against numbers stated in the spec
# ------------------------------------------------------------------------------------------------


def test_reference_matches_spec_figures():
    ref = RefState([30, 50, 50, 0, 0, 0])
    total, events = 0.0, []
    for _ in range(100):
        ref, r, _, term, trunc, ev = ref_step(ref, [0.7, 0, 0])
        total += r
        events.append(ev)
        if term or trunc:
            break
    # "the fastest straight flight passes the third plane after about 38 steps", "perfect ~490"
    assert ref.steps == 38 and events[-1] == "success"
    assert 481.0 <= total <= 491.0


# ------------------------------------------------------------------------------------------------
# 2. events and reward terms
# ------------------------------------------------------------------------------------------------


def test_pass_all_three_windows(runner_cls):
    runner = runner_cls()
    runner.reset([30, 50, 50, 0, 0, 0])
    recs = run_episode(runner, RefState([30, 50, 50, 0, 0, 0]), forward)
    events = [r["out"]["event"] for r in recs]
    ref_events = [r["ref_event"] for r in recs]
    # the TorchRL env and the gym adapter report the same event words for these steps
    assert [e for e in events if e] == ["passed_window", "passed_window", "success"]
    assert events == ref_events
    assert len(recs) == 38
    total = sum(r["out"]["reward"] for r in recs)
    ref_total = sum(r["ref_reward"] for r in recs)
    assert total == pytest.approx(ref_total, abs=1e-3)
    assert 481.0 <= total <= 491.0
    # the window bonuses appear on the three crossing steps
    bonus_steps = [i for i, r in enumerate(recs) if "window" in r["terms"]]
    assert [recs[i]["terms"]["window"] for i in bonus_steps] == [40.0, 80.0, 150.0]
    assert [events[i] for i in bonus_steps] == ["passed_window", "passed_window", "success"]
    last = recs[-1]
    assert last["out"]["terminated"] and not last["out"]["truncated"]
    shaping_only = sum(v for k, v in last["terms"].items() if k not in ("window", "success"))
    assert last["out"]["reward"] - shaping_only == pytest.approx(150.0 + 200.0, abs=1e-4)
    for i, expected in zip(bonus_steps[:2], (40.0, 80.0)):
        rest = sum(v for k, v in recs[i]["terms"].items() if k != "window")
        assert recs[i]["out"]["reward"] - rest == pytest.approx(expected, abs=1e-4)
    if runner_cls is GymRunner:
        assert last["out"]["info"]["success"].item() is True
    else:
        assert last["out"]["done"]
        assert last["out"]["episode_reward"] == pytest.approx(total, abs=1e-3)


def test_miss_second_window(runner_cls):
    # drifts +1.25 per step in y: window 1 crossed at y = 58.75 (inside), window 2 at y = 67.5 (outside)
    start = [50, 50, 50, 3.0, 2.5, 0.0]
    runner = runner_cls()
    runner.reset(start)
    recs = run_episode(runner, RefState(start), zero)
    events = [r["out"]["event"] for r in recs]
    assert events[6] == "passed_window" and recs[6]["out"]["passed"] == 1
    assert events[-1] == "missed_window" and len(recs) == 14
    assert [e for e in events if e] == ["passed_window", "missed_window"]
    last = recs[-1]
    assert last["out"]["terminated"] and not last["out"]["truncated"]
    assert last["out"]["passed"] == 1
    assert last["out"]["state"][1] == pytest.approx(67.5, abs=1e-4)
    assert last["terms"]["missed_window"] == -50.0
    rest = sum(v for k, v in last["terms"].items() if k != "missed_window")
    assert last["out"]["reward"] == pytest.approx(rest - 50.0, abs=1e-4)
    assert sum(r["out"]["reward"] for r in recs) == pytest.approx(sum(r["ref_reward"] for r in recs), abs=1e-3)


# start near each face, velocity toward it; lateral offsets/velocities make the environment terms non-zero
OOB_CASES = {
    "x_low": ([0.5, 55, 45, -3, 1, -1], [-0.7, 0, 0], (0, 0.0)),
    "x_high": ([99.5, 55, 45, 3, 1, -1], [0.7, 0, 0], (0, 100.0)),
    "y_low": ([40, 0.5, 45, 1, -3, -1], [0, -0.7, 0], (1, 0.0)),
    "y_high": ([40, 99.5, 45, 1, 3, -1], [0, 0.7, 0], (1, 100.0)),
    "z_low": ([40, 55, 0.5, 1, 1, -3], [0, 0, -0.7], (2, 0.0)),
    "z_high": ([40, 55, 99.5, 1, 1, 3], [0, 0, 0.7], (2, 100.0)),
}


@pytest.mark.parametrize("face", list(OOB_CASES))
def test_out_of_bounds_each_face(runner_cls, face):
    start, action, (axis, clipped) = OOB_CASES[face]
    runner = runner_cls()
    runner.reset(start)
    out = runner.step(action)
    ref, r_ref, terms, *_ = ref_step(RefState(start), action)
    assert out["terminated"] and not out["truncated"]
    assert out["event"] == "out_of_bounds"
    # clipped back into the box, other coordinates integrated normally
    assert out["state"][axis] == clipped
    assert np.all((out["state"][:3] >= 0.0) & (out["state"][:3] <= 100.0))
    np.testing.assert_allclose(out["state"], ref.vec(), atol=1e-5)
    # exact reward: base, -50 and the shaping terms, but no centering / lateral terms
    assert "centering" not in terms and "lateral" not in terms
    expected = -0.1 - 50.0 + terms["progress"] + terms["alignment"] + terms["stability"] + terms["corridor"]
    assert out["reward"] == pytest.approx(expected, abs=1e-5)
    assert terms["stability"] < -0.03  # the shaping stability term IS applied (|vy|+|vz| >= 2)
    # the environment terms would have changed the reward measurably
    p, v = ref.pos, ref.vel
    env_terms = 0.003 * (abs(p[1] - 50) + abs(p[2] - 50)) + 0.02 * (abs(v[1]) + abs(v[2]))
    assert env_terms > 0.05
    assert abs(out["reward"] - (expected - env_terms)) > 0.05


def test_out_of_bounds_hand_value_x_low():
    # v' = (-3, 1, -1), p' = (-1, 55.5, 44.5) -> clipped (0, 55.5, 44.5)
    # r = -0.1 - 50 + progress 0.25*(59.5 - 60) + align (0.3 - 0.1*(0.55 + 0.55)) + stab -0.02*2 = -50.075
    runner = GymRunner()
    runner.reset(OOB_CASES["x_low"][0])
    out = runner.step(OOB_CASES["x_low"][1])
    assert out["reward"] == pytest.approx(-50.075, abs=1e-5)
    np.testing.assert_allclose(out["state"], [0.0, 55.5, 44.5, -3, 1, -1], atol=1e-6)


def test_out_of_bounds_skips_window_logic(runner_cls):
    # x' = 60 would cross the first plane inside the opening, but z' = 101 leaves the box on the same step
    start = [59, 50, 99.5, 2.0, 0, 3.0]
    runner = runner_cls()
    runner.reset(start)
    out = runner.step([0, 0, 0])
    assert out["event"] == "out_of_bounds" and out["terminated"]
    assert out["passed"] == 0
    assert out["state"][2] == 100.0
    # progress against the (unchanged) first plane: 0.25 * (1 - 0); z clipped to 100 -> alignment 0.3 - 0.1*5;
    # stability -0.02 * 3; no corridor bonus (z outside the opening)
    assert out["reward"] == pytest.approx(-0.1 - 50 + 0.25 - 0.2 - 0.06, abs=1e-5)


def test_exactly_on_box_face_is_inside(runner_cls):
    runner = runner_cls()
    runner.reset([99.5, 50, 50, 1.0, 0, 0])
    out = runner.step([0, 0, 0])
    assert out["state"][0] == 100.0
    assert not out["terminated"] and out["event"] is None


def test_timeout_at_220(runner_cls):
    start = [30, 50, 50, 0, 0, 0]
    runner = runner_cls()
    runner.reset(start)
    recs = run_episode(runner, RefState(start), zero)
    assert len(recs) == 220
    for r in recs[:-1]:
        assert not r["out"]["terminated"] and not r["out"]["truncated"] and r["out"]["event"] is None
        assert r["out"]["reward"] == pytest.approx(0.2, abs=1e-6)  # -0.1 + alignment 0.3
    last = recs[-1]["out"]
    assert last["truncated"] and not last["terminated"]
    assert last["event"] == "timeout" and last["steps"] == 220
    assert last["reward"] == pytest.approx(0.2 - 10.0, abs=1e-5)
    assert sum(r["out"]["reward"] for r in recs) == pytest.approx(219 * 0.2 - 9.8, abs=1e-3)


def test_timeout_step_with_window_pass(runner_cls):
    # creeps toward the first plane at 0.0045555 per step: 59.9977 after step 219, 60.0023 after step 220
    start = [59.0, 50, 50, 0.009111, 0, 0]
    runner = runner_cls()
    runner.reset(start)
    # float32 accumulation drifts ~2e-4 from the float64 reference over 220 steps (margin to the plane: 2e-3)
    recs = run_episode(runner, RefState(start), zero, state_tol=1e-3)
    assert len(recs) == 220
    assert all(r["out"]["passed"] == 0 for r in recs[:-1])
    last = recs[-1]
    assert last["out"]["truncated"] and not last["out"]["terminated"]
    assert last["out"]["passed"] == 1
    assert "timeout" not in last["terms"] and last["terms"]["window"] == 40.0
    # no -10: reward = -0.1 + 40 + progress against plane 70 + alignment 0.3 (no corridor at 70)
    assert last["out"]["reward"] == pytest.approx(-0.1 + 40.0 + 0.25 * 0.0045555 + 0.3, abs=1e-4)
    assert last["out"]["reward"] == pytest.approx(last["ref_reward"], abs=1e-4)
    if runner_cls is GymRunner:
        assert last["out"]["event"] == "passed_window"
        assert last["out"]["info"]["success"].item() is False
    else:
        # the TorchRL env reports the episode's *ending* event on a done step (see its docstring)
        assert last["out"]["event"] in ("passed_window", "timeout")
    assert sum(r["out"]["reward"] for r in recs) == pytest.approx(sum(r["ref_reward"] for r in recs), abs=1e-3)


def test_timeout_step_with_window_pass_torchrl_preset_steps():
    runner = TorchRLRunner()
    runner.reset([59.5, 50, 50, 1.5, 0, 0], steps=219)
    out = runner.step([0, 0, 0])
    ref, r_ref, terms, term, trunc, ev = ref_step(RefState([59.5, 50, 50, 1.5, 0, 0], steps=219), [0, 0, 0])
    assert (term, trunc, ev) == (False, True, "passed_window")
    assert out["truncated"] and not out["terminated"] and out["done"] and out["passed"] == 1
    assert out["steps"] == 220
    assert out["reward"] == pytest.approx(r_ref, abs=1e-5)
    assert out["reward"] == pytest.approx(-0.1 + 40 + 0.25 * 0.75 + 0.3, abs=1e-5)


@pytest.mark.parametrize(
    "start, target, event",
    [
        ([59.5, 61.0, 50, 1.0, 0, 0], 0, "missed_window"),
        ([40, 50, 99.5, 0, 0, 3.0], 0, "out_of_bounds"),
        ([79.5, 50, 50, 1.0, 0, 0], 2, "success"),
    ],
)
def test_termination_on_step_220_is_not_a_timeout(start, target, event):
    runner = TorchRLRunner()
    runner.reset(start, steps=219, target=target, passed=target)
    out = runner.step([0, 0, 0])
    ref, r_ref, terms, term, trunc, ref_event = ref_step(
        RefState(start, steps=219, target=target, passed=target), [0, 0, 0]
    )
    assert (term, trunc, ref_event) == (True, False, event) and "timeout" not in terms
    assert out["terminated"] and not out["truncated"] and out["event"] == event
    assert out["steps"] == 220
    assert out["reward"] == pytest.approx(r_ref, abs=1e-4)
    if event == "success":
        assert out["passed"] == 3 and out["reward"] > 349.0


def test_corridor_bonus_and_alignment_hand_checked(runner_cls):
    # v' = (1.1, 0.35, -0.05), p' = (58.55, 53.175, 45.975)
    # -0.1 - 0.003*7.2 - 0.02*0.4 + progress 0.25*(2 - 1.45) + align 0.3 - 0.1*0.72 - 0.02*0.4 + corridor 0.1
    start, action = [58, 53, 46, 1.0, 0.4, -0.2], [0.2, -0.1, 0.3]
    runner = runner_cls()
    runner.reset(start)
    out = runner.step(action)
    np.testing.assert_allclose(out["state"], [58.55, 53.175, 45.975, 1.1, 0.35, -0.05], atol=1e-5)
    expected = -0.1 - 0.0216 - 0.008 + 0.1375 + 0.228 - 0.008 + 0.1
    assert expected == pytest.approx(0.3279, abs=1e-12)
    assert out["reward"] == pytest.approx(expected, abs=1e-5)
    assert ref_step(RefState(start), action)[1] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(
    "x, y, bonus",
    [
        (58.1, 50.0, True),  # |x' - 60| = 1.9 <= max(1.5, 0.5*3 + 0.5) = 2
        (58.0, 50.0, True),  # exactly at the reach
        (57.9, 50.0, False),  # 2.1: too far
        (58.5, 60.5, False),  # close enough but outside the opening
        (58.5, 60.0, True),  # on the edge of the opening (edges count as inside)
    ],
)
def test_corridor_reach_and_opening(runner_cls, x, y, bonus):
    runner = runner_cls()
    runner.reset([x, y, 50, 0, 0, 0])
    out = runner.step([0, 0, 0])
    ref, r_ref, terms, *_ = ref_step(RefState([x, y, 50, 0, 0, 0]), [0, 0, 0])
    assert (terms["corridor"] == 0.1) is bonus
    assert out["reward"] == pytest.approx(r_ref, abs=1e-5)
    align = 0.3 - 0.1 * abs(y - 50) / 10
    assert out["reward"] == pytest.approx(-0.1 - 0.003 * abs(y - 50) + align + (0.1 if bonus else 0.0), abs=1e-5)


def test_alignment_clip_and_window_size(runner_cls):
    # |y-50|/10 + |z-50|/10 = 9 -> 0.3 - 0.9 clipped to -0.3
    runner = runner_cls()
    runner.reset([40, 95, 5, 0, 0, 0])
    out = runner.step([0, 0, 0])
    assert out["reward"] == pytest.approx(-0.1 - 0.003 * 90 - 0.3, abs=1e-5)
    # a window of 60 scales the alignment: 0.3 - 0.1 * (20/30)
    runner.reset([40, 70, 50, 0, 0, 0], window=60.0)
    out = runner.step([0, 0, 0])
    assert out["reward"] == pytest.approx(-0.1 - 0.003 * 20 + 0.3 - 0.1 * 20 / 30, abs=1e-5)


def test_corridor_uses_target_after_window_logic(runner_cls):
    # x' = 60.25 right after passing plane 60: the target is now 70 (9.75 away): no corridor bonus;
    # progress against 70: 0.25 * (10.5 - 9.75)
    runner = runner_cls()
    runner.reset([59.5, 50, 50, 1.5, 0, 0])
    out = runner.step([0, 0, 0])
    assert out["event"] == "passed_window"
    assert out["reward"] == pytest.approx(-0.1 + 40.0 + 0.25 * 0.75 + 0.3, abs=1e-5)


@pytest.mark.parametrize("window, passes", [(20.0, False), (40.0, True)])
def test_window_size_decides_inside(runner_cls, window, passes):
    # crosses plane 60 at y' = 65.0
    runner = runner_cls()
    runner.reset([59.5, 64.5, 50, 1.0, 1.0, 0], window=window)
    out = runner.step([0, 0, 0])
    assert out["event"] == ("passed_window" if passes else "missed_window")
    assert out["terminated"] is (not passes)


@pytest.mark.parametrize(
    "start, action, progress",
    [
        ([30, 50, 50, 3.0, 0, 0], [0.7, 0, 0], 0.375),  # 1.5 per step: unclipped
        ([30, 50, 50, -3.0, 0, 0], [-0.7, 0, 0], -0.375),
    ],
)
def test_progress_default(runner_cls, start, action, progress):
    runner = runner_cls()
    runner.reset(start)
    out = runner.step(action)
    assert out["reward"] == pytest.approx(-0.1 + progress + 0.3, abs=1e-5)


@pytest.mark.parametrize(
    "start, action, progress",
    [
        ([30, 50, 50, 5.0, 0, 0], [0.7, 0, 0], 0.4),  # 0.25 * 2.5 = 0.625 -> 0.4
        ([30, 50, 50, -5.0, 0, 0], [-0.7, 0, 0], -0.4),
    ],
)
def test_progress_clip(runner_cls, start, action, progress):
    # with the default v_max the step length is at most 1.5 (progress <= 0.375): raise v_max to reach the clip
    runner = runner_cls(v_max=5.0)
    runner.reset(start)
    out = runner.step(action)
    assert abs(out["state"][3]) == 5.0  # velocity clipped at v_max
    assert out["reward"] == pytest.approx(-0.1 + progress + 0.3, abs=1e-5)


def test_plane_crossing_boundaries(runner_cls):
    runner = runner_cls()
    # x' lands exactly on the plane: x < xt <= x' -> crossed; y' exactly on the edge -> inside
    runner.reset([59.5, 59.5, 50, 1.0, 1.0, 0])
    out = runner.step([0, 0, 0])
    assert out["state"][0] == 60.0 and out["state"][1] == 60.0
    assert out["event"] == "passed_window" and out["passed"] == 1
    # just outside the edge -> missed
    runner.reset([59.5, 60.0, 50, 1.0, 1.0, 0])
    out = runner.step([0, 0, 0])
    assert out["event"] == "missed_window" and out["terminated"]


def test_action_and_velocity_clipping(runner_cls):
    runner = runner_cls()
    runner.reset([30, 50, 50, 2.9, -2.9, 0.0])
    out = runner.step([5.0, -5.0, 0.3])
    # vx: 2.9 + 0.35 -> 3.0 (v_max), vy: -2.9 - 0.35 -> -3.0, vz: 0 + 0.15
    np.testing.assert_allclose(out["state"][3:], [3.0, -3.0, 0.15], atol=1e-6)
    np.testing.assert_allclose(out["state"][:3], [31.5, 48.5, 50.075], atol=1e-5)


def test_random_trajectories_match_reference(runner_cls):
    rng = np.random.default_rng(1234)
    for _ in range(4):
        start = [30.0, 50 + rng.normal(0, 5), 50 + rng.normal(0, 5), *rng.normal(0, 0.1, 3)]
        runner = runner_cls()
        runner.reset(start)

        def policy(ref, recs):
            return [0.6 + rng.normal(0, 0.6), rng.normal(0, 0.6), rng.normal(0, 0.6)]

        recs = run_episode(runner, RefState(start), policy, step_tol=2e-4)
        total = sum(r["out"]["reward"] for r in recs)
        assert total == pytest.approx(sum(r["ref_reward"] for r in recs), abs=1e-3)


# ------------------------------------------------------------------------------------------------
# 6. parameter validation
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.0, -0.5])
def test_bad_dt(dt):
    with pytest.raises(ValueError, match=r"dt.*" + str(dt)):
        TaskParams(dt=dt)
    with pytest.raises(ValueError, match=r"dt.*" + str(dt)):
        UAVWindowEnv(dt=dt)


@pytest.mark.parametrize("max_steps", [-1, -220])
def test_bad_max_steps(max_steps):
    with pytest.raises(ValueError, match=r"max_steps.*" + str(max_steps)):
        TaskParams(max_steps=max_steps)
    with pytest.raises(ValueError, match=r"max_steps.*" + str(max_steps)):
        UAVWindowEnv(max_steps=max_steps)


def test_bad_nonfinite_param():
    with pytest.raises(ValueError, match="v_max.*nan"):
        TaskParams(v_max=float("nan"))


def test_default_params_are_the_spec():
    p = TaskParams()
    assert p.planes == (60.0, 70.0, 80.0)
    assert (p.dt, p.v_max, p.action_bound, p.max_steps, p.box) == (0.5, 3.0, 0.7, 220, 100.0)
    assert p.window_rewards == (40.0, 80.0, 150.0) and p.success_reward == 200.0
    assert p.corridor_reach == 2.0


# ------------------------------------------------------------------------------------------------
# 7. curriculum
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ep, w", [(0, 60.0), (200, 50.0), (400, 40.0), (799, 20.05), (800, 20.0), (3000, 20.0)])
def test_curriculum(ep, w):
    assert WindowCurriculum().size(ep) == pytest.approx(w, abs=1e-9)
    assert WindowCurriculum().size(ep) == pytest.approx(20 + 40 * max(0.0, 1 - ep / 800), abs=1e-9)


def test_curriculum_tensor_and_disabled():
    eps = torch.tensor([0, 400, 800, 3000])
    np.testing.assert_allclose(WindowCurriculum().size(eps).numpy(), [60.0, 40.0, 20.0, 20.0], atol=1e-5)
    off = WindowCurriculum(enabled=False)
    assert all(off.size(ep) == 20.0 for ep in (0, 400, 800, 3000))
    assert off.size(eps).tolist() == [20.0] * 4
    assert math.isclose(WindowCurriculum().size(100), 55.0)
