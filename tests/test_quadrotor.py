"""The quadrotor body (docs/task.md "The quadrotor body") against physics: an independent float64 rigid-body
reference written from that page, hover, free fall, the body-rate lag, the unit quaternion, the specs, the
gymnasium adapter, bad parameters and the crash event; the point mass keeps its results."""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import EnvSpec, UAVWindowEnv, make_env, task_from
from uav_snn_rl.envs import dynamics as D
from uav_snn_rl.envs.quadrotor import Quadrotor, QuadrotorParams
from uav_snn_rl.envs.tasks import feature_count

# ------------------------------------------------------------------------------------------------
# The reference: plain numpy float64, one row, written from docs/task.md (not from the env's code)
# ------------------------------------------------------------------------------------------------
# the two airframes of docs/task.md: the Crazyflie 2.x (body=quadrotor) and the PX4 x500 (body=x500)
CRAZYFLIE = SimpleNamespace(
    M=0.027, ARM=0.0397, J=np.array([1.4e-5, 1.4e-5, 2.17e-5]), KF=3.16e-10, KM=7.94e-12, TW=2.25, TAU_M=0.03,
    DRAG=0.0056, MAX_RATE=np.array([8.0, 8.0, 3.0]), K_RATE=np.array([20.0, 20.0, 10.0]),
)  # fmt: skip
X500_REF = SimpleNamespace(
    M=2.064, ARM=0.2461, J=np.array([0.0238, 0.0239, 0.0440]), KF=9.375e-8, KM=1.5e-9, TW=1.69, TAU_M=0.025,
    DRAG=0.25, MAX_RATE=np.array([3.84, 3.84, 3.49]), K_RATE=np.array([10.0, 10.0, 5.0]),
)  # fmt: skip
AIRFRAMES = {"quadrotor": CRAZYFLIE, "x500": X500_REF}
G, H, SUB, TILT, SCALE, BOX = 9.81, 0.004, 10, 60.0, 0.1, 100.0


def quat_to_rot(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def allocation(a=CRAZYFLIE):
    """[T, tau_x, tau_y, tau_z] = A f for the X frame: motors at (+-d, +-d), spins as docs/task.md states."""
    d = a.ARM / math.sqrt(2)
    xs, ys, spins = np.array([d, -d, -d, d]), np.array([-d, -d, d, d]), np.array([-1.0, 1.0, -1.0, 1.0])
    return np.stack([np.ones(4), ys, -xs, spins * a.KM / a.KF])


def ref_control_step(p, v, q, w, f, cmd, wind=None, a=CRAZYFLIE):
    """One control step of docs/task.md in metres for airframe ``a``; returns (p, v, q, w, f, ground contact)."""
    A = allocation(a)
    A_INV = np.linalg.inv(A)
    M, J = a.M, a.J
    c = np.clip(cmd, -1, 1)
    t_max = a.TW * M * G
    thrust_cmd, rate_cmd = (c[0] + 1) / 2 * t_max, c[1:] * a.MAX_RATE
    ground = False
    for _ in range(SUB):
        tau_cmd = J * a.K_RATE * (rate_cmd - w) + np.cross(w, J * w)
        f_cmd = np.clip(A_INV @ np.concatenate([[thrust_cmd], tau_cmd]), 0.0, t_max / 4)
        f = f_cmd + (f - f_cmd) * math.exp(-H / a.TAU_M)
        wrench = A @ f
        acc = (quat_to_rot(q) @ np.array([0, 0, wrench[0]]) - a.DRAG * v + (0 if wind is None else wind)) / M
        v = v + H * (acc - np.array([0, 0, G]))
        p = p + H * v
        w = w + H * (wrench[1:] - np.cross(w, J * w)) / J
        q = q + 0.5 * H * quat_mul(q, np.concatenate([[0.0], w]))
        q = q / np.linalg.norm(q)
        if p[2] < 0:
            p[2], v, ground = 0.0, np.zeros(3), True
    return p, v, q, w, f, ground


def ref_event(p_units, q, ground):
    """The body's part of the step's event: crashed (ground or tilt), else out of bounds, else None."""
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, quat_to_rot(q)[2, 2]))))
    if ground or tilt > TILT:
        return "crashed"
    x, y, z = p_units
    if not (0 <= x <= BOX and 0 <= y <= BOX and z <= BOX):
        return "out_of_bounds"
    return None


# ------------------------------------------------------------------------------------------------


def _env(n=1, task=None, body="quadrotor", **kw):
    return UAVWindowEnv(num_envs=n, seed=0, task=task, body=body, **kw)


def _hover_cmd(a=CRAZYFLIE):
    return 2.0 / a.TW - 1.0


def _split(env, row):
    b = env._state.body[row].double().numpy()
    pos, vel = env._state.pos[row].double().numpy(), env._state.vel[row].double().numpy()
    return pos * SCALE, vel * SCALE, b[:4], b[4:7], b[7:11]


@pytest.mark.parametrize("body, task", [("quadrotor", None), ("quadrotor", "offsets"), ("x500", None)])
def test_the_env_follows_the_float64_reference_step_by_step(body, task):
    """Random command sequences; every control step starts the reference from the env's state."""
    n = 24
    a = AIRFRAMES[body]
    env = _env(n, task, body=body)
    env.reset_all()
    gen = torch.Generator().manual_seed(1)
    active = np.ones(n, dtype=bool)
    seen = set()
    for step in range(60):
        cmd = (torch.rand(n, 4, generator=gen) * 2.4 - 1.2) * torch.tensor([0.4, 0.5, 0.5, 0.5])
        cmd[:, 0] += _hover_cmd(a) + 0.05
        before = [_split(env, i) for i in range(n)]
        out = env.step_outputs(cmd)
        for i in np.nonzero(active)[0]:
            p, v, q, w, f, ground = ref_control_step(*before[i], cmd[i].double().numpy(), a=a)
            got = _split(env, i)
            p_units = np.clip(p / SCALE, 0.0, BOX)
            np.testing.assert_allclose(got[0] / SCALE, p_units, atol=2e-4, err_msg=f"position, step {step} row {i}")
            np.testing.assert_allclose(got[1], v, atol=2e-5, err_msg=f"velocity, step {step} row {i}")
            np.testing.assert_allclose(got[2], q, atol=2e-6, err_msg=f"quaternion, step {step} row {i}")
            np.testing.assert_allclose(got[3], w, atol=1e-4, err_msg=f"rates, step {step} row {i}")
            # float32 thrusts: the tolerance scales with the airframe's thrust (the Crazyflie's 1e-7 N at 0.149 N)
            f_tol = 1e-7 * (a.TW * a.M) / (CRAZYFLIE.TW * CRAZYFLIE.M)
            np.testing.assert_allclose(got[4], f, atol=f_tol, err_msg=f"motors, step {step} row {i}")
            event = D.EVENT_NAMES[int(out["event"][i])]
            want = ref_event(p / SCALE, q, ground)
            if want is not None:
                assert event == want, (step, i, event, want)
                seen.add(want)
            else:
                assert event not in ("crashed", "out_of_bounds"), (step, i, event)
        active &= ~out["done"].squeeze(-1).numpy()
    assert "crashed" in seen  # the random commands did tilt some rows beyond the limit


@pytest.mark.parametrize("body", ["quadrotor", "x500"])
def test_hover_at_the_hover_thrust_stays_put(body):
    env = _env(2, body=body)
    env.reset_all(state=torch.tensor([[30.0, 50.0, 50.0, 0.0, 0.0, 0.0]] * 2))
    for _ in range(75):  # 3 s
        out = env.step_outputs(torch.tensor([[_hover_cmd(AIRFRAMES[body]), 0.0, 0.0, 0.0]] * 2))
    assert not bool(out["done"].any())
    np.testing.assert_allclose(out["state"][:, :3].numpy(), [[30.0, 50.0, 50.0]] * 2, atol=1e-3)  # 0.1 mm
    np.testing.assert_allclose(out["state"][:, 3:].numpy(), 0.0, atol=1e-3)


def test_free_fall_with_zero_thrust_follows_the_motor_lag_then_g():
    """No drag, zero thrust commanded: the motors decay from hover, f_n = f_hover alpha^n (alpha = exp(-h/tau_m),
    the exact lag), so a_n = -g (1 - alpha^n) on sub-step n; the stated semi-implicit Euler sums it
    (v_n = h sum a_k, p_n = h sum v_k) and the continuous drop g t^2/2 - g tau (t - tau (1 - exp(-t/tau))) is
    that within the integrator's first order."""
    env = _env(1, body=Quadrotor(QuadrotorParams(drag=0.0)))
    env.reset_all(state=torch.tensor([[30.0, 50.0, 90.0, 0.0, 0.0, 0.0]]))
    alpha, v, drop_scheme, vz_prev = math.exp(-H / CRAZYFLIE.TAU_M), 0.0, 0.0, 0.0
    for k in range(1, 26):
        out = env.step_outputs(torch.tensor([[-1.0, 0.0, 0.0, 0.0]]))
        for n in range((k - 1) * SUB + 1, k * SUB + 1):
            v += H * G * (1 - alpha**n)
            drop_scheme += H * v
        t = k * 0.04
        drop = 0.5 * G * t * t - G * CRAZYFLIE.TAU_M * (t - CRAZYFLIE.TAU_M * (1 - math.exp(-t / CRAZYFLIE.TAU_M)))
        z = float(out["state"][0, 2]) * SCALE
        assert abs((9.0 - z) - drop_scheme) < 1e-5 + 1e-5 * drop_scheme, (t, 9.0 - z, drop_scheme)
        assert abs((9.0 - z) - drop) < G * t * (H + CRAZYFLIE.TAU_M * (1 - alpha)), (t, 9.0 - z, drop)
        vz = float(out["state"][0, 5]) * SCALE
        if t > 0.6:  # motors at exp(-20) of hover: free fall at g
            assert abs((vz - vz_prev) / 0.04 + G) < 1e-3
        vz_prev = vz
    assert not bool(out["done"])


def test_a_body_rate_step_follows_the_stated_lag():
    """tau_m w'' + w' = k (w* - w): the rate loop with the motor lag, exact for one axis without saturation."""
    env = _env(1)
    env.reset_all(state=torch.tensor([[30.0, 50.0, 50.0, 0.0, 0.0, 0.0]]))
    cmd = 0.25
    w_star, k = cmd * CRAZYFLIE.MAX_RATE[0], CRAZYFLIE.K_RATE[0]
    wn, zeta = math.sqrt(k / CRAZYFLIE.TAU_M), 1 / (2 * math.sqrt(k * CRAZYFLIE.TAU_M))
    wd = wn * math.sqrt(1 - zeta**2)
    for i in range(1, 8):
        env.step_outputs(torch.tensor([[_hover_cmd(), cmd, 0.0, 0.0]]))
        t = i * 0.04
        want = w_star * (
            1 - math.exp(-zeta * wn * t) * (math.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * math.sin(wd * t))
        )
        got = float(env._state.body[0, 4])
        assert abs(got - want) < 0.03 * w_star, (t, got, want)
        assert abs(float(env._state.body[0, 5])) < 1e-6 and abs(float(env._state.body[0, 6])) < 1e-6


def test_the_quaternion_stays_unit_and_the_observation_carries_the_attitude():
    env = make_env(num_envs=64, seed=3, task="offsets", body="quadrotor")  # no sensor noise: the exact attitude
    td = env.reset()
    n = feature_count(env.base_env.task)
    assert td["observation"].shape == (64, n + 16)
    np.testing.assert_allclose(td["features"][:, n : n + 9].numpy(), np.tile(np.eye(3).flatten(), (64, 1)), atol=1e-6)
    env = make_env(num_envs=64, seed=3, task="full", body="quadrotor")
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(100):
        td["action"] = torch.randn(64, 4, generator=gen) * 0.3
        _, td = env.step_and_maybe_reset(td)
        norm = env.base_env._state.body[:, :4].norm(dim=-1)
        assert float((norm - 1).abs().max()) < 1e-6
    assert make_env(num_envs=2, body="quadrotor").observation_spec["observation"].shape == (2, 22)


@pytest.mark.parametrize("body, task", [("quadrotor", None), ("quadrotor", "full"), ("x500", "full")])
def test_specs_pass_check_env_specs(body, task):
    check_env_specs(make_env(num_envs=3, seed=0, task=task, body=body))


@pytest.mark.parametrize("task", [None, "offsets"])
def test_the_gymnasium_adapter_passes_check_env(task):
    env = gym.make("UAVWindow-v0", task=task, body="quadrotor")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.action_space.shape == (4,) and obs.shape == (
        16 + (6 if task is None else feature_count(task_from(task))),
    )
    with pytest.raises(ValueError, match=r"^action must have shape \(4,\)"):
        env.step(np.zeros(3, dtype=np.float32))


@pytest.mark.parametrize(
    "override, key, rule",
    [
        ({"mass": 0.0}, "mass", "> 0"),
        ({"mass": -0.1}, "mass", "> 0"),
        ({"thrust_to_weight": 1.0}, "thrust_to_weight", "> 1"),
        ({"control_dt": 0.03}, "control_dt", "a whole number of simulation steps"),
        ({"tilt_limit": 0.0}, "tilt_limit", r"in \(0, 180\)"),
        ({"tilt_limit": 180.0}, "tilt_limit", r"in \(0, 180\)"),
        ({"inertia": (1e-5, 0.0, 1e-5)}, "inertia", "> 0"),
    ],
)
def test_bad_parameters_are_refused_in_one_line_naming_the_key(override, key, rule):
    with pytest.raises(ValueError, match=rf"^quadrotor\.{key}=\S.* is invalid: must be {rule}[^\n]*$"):
        QuadrotorParams(**override)


def test_a_crash_ends_the_episode_on_the_ground_or_beyond_the_tilt_limit():
    assert D.EVENT_NAMES[:7] == (
        "none",
        "passed_window",
        "success",
        "missed_window",
        "out_of_bounds",
        "timeout",
        "hit_wall",
    )
    assert D.EVENT_NAMES[D.EVENT_CRASHED] == "crashed" and D.ENDING_EVENTS[-1] == "crashed"
    env = _env(2)
    env.reset_all(state=torch.tensor([[30.0, 50.0, 0.1, 0.0, 0.0, -5.0], [30.0, 50.0, 50.0, 0.0, 0.0, 0.0]]))
    body = env._state.body.clone()
    half = math.radians(65.0) / 2  # row 1: rolled by 65 degrees, beyond the 60 degree limit
    body[1, :4] = torch.tensor([math.cos(half), math.sin(half), 0.0, 0.0])
    env.set_body_state(body)
    out = env.step_outputs(torch.tensor([[-1.0, 0.0, 0.0, 0.0], [_hover_cmd(), 0.0, 0.0, 0.0]]))
    assert [D.EVENT_NAMES[int(e)] for e in out["event"]] == ["crashed", "crashed"]
    assert out["terminated"].all() and float(out["state"][0, 2]) == 0.0
    assert torch.allclose(out["reward"].squeeze(-1) < -40, torch.tensor([True, True]))


def test_every_level_flies_with_the_quadrotor_and_its_reference_controller_passes():
    from uav_snn_rl.evaluation.evaluate import evaluate

    r = evaluate("pd", EnvSpec(task="paper", body="quadrotor"), episodes=16)
    assert r["success_rate"] == 1.0 and r["body"] == "quadrotor" and "crashed" in r["events"]
    r = evaluate("pd", EnvSpec(task="paper", body="x500"), episodes=16)  # its own gains (else 22%)
    assert r["success_rate"] == 1.0 and r["body"] == "x500"
    for task in ("offsets", "shapes", "corridor", "wind", "full"):
        env = make_env(num_envs=4, seed=0, task=task, body="quadrotor")
        td = env.rollout(5, break_when_any_done=False)
        assert td["next", "observation"].shape[-1] == env.base_env.observation_spec["features"].shape[-1]


def test_the_point_mass_keeps_its_state_and_old_checkpoints_load():
    env = UAVWindowEnv(num_envs=3, seed=0)
    env.reset()
    assert env._state.body.shape == (3, 0) and env.action_spec.shape == (3, 3)
    saved = env.get_task_state()
    del saved["task_state"]["body"]  # a checkpoint from before the body had its own state
    a = torch.full((3, 3), 0.3)
    want = UAVWindowEnv(num_envs=3, seed=0)
    want.set_task_state(env.get_task_state())
    env.set_task_state(saved)
    assert torch.equal(env.step_outputs(a)["state"], want.step_outputs(a)["state"])


def test_wind_acts_as_a_force_of_the_stated_share_of_the_weight():
    """A level's wind acceleration W acts on the quadrotor as the force m g W / env.action_bound."""
    task = {"name": "windy", "train": {"wind": 0.1}, "heldout": {"wind": 0.1}}
    env = _env(1, task=task, body=Quadrotor(QuadrotorParams(drag=0.0)))
    env.reset_all(state=torch.tensor([[30.0, 50.0, 50.0, 0.0, 0.0, 0.0]]))
    wind = env.disturbances.wind[0].double().numpy()
    out = env.step_outputs(torch.tensor([[_hover_cmd(), 0.0, 0.0, 0.0]]))
    acc = out["state"][0, 3:].double().numpy() * SCALE / 0.04
    np.testing.assert_allclose(acc, G * wind / 0.7, rtol=1e-3, atol=1e-4)


def test_the_config_has_a_body_key_refused_in_one_line_when_unknown(compose):
    from uav_snn_rl.training.config import ConfigError, validate
    from uav_snn_rl.training.trainer import build

    assert compose().body == "point_mass"
    with pytest.raises(ConfigError, match=r"^body='blimp' is invalid: must be one of point_mass, quadrotor, x500$"):
        validate(compose("body=blimp"))
    cfg = compose("experiment=fast", "body=quadrotor", "task=offsets", "collector.num_envs=4")
    validate(cfg)
    parts = build(cfg)
    assert parts.env.base_env.body.name == "quadrotor" and parts.env.action_spec.shape[-1] == 4
    assert parts.env.observation_spec["observation"].shape[-1] == 21 + 16
    parts = build(compose("experiment=quadrotor", "body=x500", "task=offsets", "collector.num_envs=4"))
    assert parts.env.base_env.body.name == "x500" and parts.env.base_env.body.p.mass == 2.064


def test_the_pictures_draw_the_quadrotors_attitude(tmp_path):
    from uav_snn_rl.envs.render import body_segments, write_flights_animation
    from uav_snn_rl.evaluation.evaluate import evaluate
    from uav_snn_rl.reporting.figures import plot_trajectories

    arm1, arm2, up = body_segments([50.0, 50.0, 50.0], [1.0, 0.0, 0.0, 0.0], size=2.0)
    assert np.allclose(arm1[:, 2], 50.0) and np.allclose(arm2[:, 2], 50.0) and np.allclose(up[1], [50, 50, 51])
    half = math.pi / 4  # rolled by 90 degrees: the thrust axis points along -y
    assert np.allclose(body_segments([0, 0, 0], [math.cos(half), math.sin(half), 0, 0], size=2.0)[2][1], [0, -1, 0])
    r = evaluate("pd", EnvSpec(task="offsets", body="quadrotor"), episodes=4, trajectories=2)
    t = r["trajectories"][0]
    assert len(t["attitude"]) == len(t["xyz"]) and np.allclose(np.linalg.norm(t["attitude"], axis=1), 1, atol=1e-5)
    flights = [{**f, "xyz": f["xyz"][:6], "attitude": f["attitude"][:6]} for f in r["trajectories"]]
    assert write_flights_animation(flights, EnvSpec(), tmp_path / "f.gif")[0].stat().st_size > 0
    plot_trajectories(r["trajectories"], D.TaskParams(), 20.0, tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 0


def test_what_the_quadrotor_has_no_map_for_yet_is_refused_in_one_line(compose):
    """The mirror maps and the relative features are written for the point mass's observation; the quadrotor's
    attitude, rates and CTBR command have none yet, so those options are refused rather than silently wrong."""
    from uav_snn_rl.envs import UAVWindowEnv
    from uav_snn_rl.training.config import ConfigError, validate

    with pytest.raises(ConfigError, match=r"^algorithm.mirror='yz' is invalid: must be none with body=quadrotor"):
        validate(compose("experiment=fast", "body=quadrotor", "algorithm.mirror=yz"))
    with pytest.raises(ConfigError, match=r"^task.observation='relative' is invalid: must be absolute with body="):
        validate(compose("experiment=fast", "body=quadrotor", "task=offsets", "task.observation=relative"))
    with pytest.raises(ValueError, match=r"^task.observation='relative' is invalid: must be absolute with body="):
        UAVWindowEnv(task={"name": "offsets", "observation": "relative"}, body="quadrotor")
    validate(compose("experiment=family", "body=quadrotor", "task=full"))  # the preset itself flies it


def test_the_reference_gains_tool_flies_the_body_with_the_gains_it_is_given(capsys):
    """tools/reference_gains.py: the x500's own gains fly the paper layout, the Crazyflie's (its defaults) do not."""
    import sys

    from tests.conftest import ROOT

    sys.path.insert(0, str(ROOT / "tools"))
    import reference_gains

    reference_gains.main(["--body", "x500", "--tasks", "paper", "--episodes", "8", "--gains", "{}", "max_tilt=30,kv=2"])
    defaults, tuned = capsys.readouterr().out.strip().splitlines()
    assert defaults.startswith("defaults  paper") and "100.0%" not in defaults
    assert tuned.startswith("{'max_tilt': 30.0, 'kv': 2.0}  paper") and "100.0%" in tuned
    with pytest.raises(SystemExit, match=r"^error: gains 'kv' is invalid: must be KEY=VALUE with KEY one of v_max,"):
        reference_gains.parse_gains("kv")
    with pytest.raises(SystemExit, match=r"^error: gains 'gain=2' is invalid: must be KEY=VALUE with KEY one of"):
        reference_gains.parse_gains("gain=2")
    with pytest.raises(SystemExit, match=r"^error: gains 'kv=fast' is invalid: 'fast' is not a number$"):
        reference_gains.parse_gains("kv=fast")
    with pytest.raises(SystemExit, match=r"^error: --body must be a quadrotor"):
        reference_gains.main(["--body", "point_mass"])
