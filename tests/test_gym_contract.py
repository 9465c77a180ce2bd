"""One gymnasium contract on every track and body: ``UAVWindow-v0`` takes the same keywords and reset options and
gives the same ``info`` keys, shapes and dtypes (docs/design.md, "Gymnasium env"), on the paper task, every level
and every body; gymnasium's checker passes on each, and TorchRL's ``GymEnv`` reads the same shapes from each."""

from __future__ import annotations

import re
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from tests.conftest import ROOT
from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.gym_env import BACKENDS, DEFAULT_RANGES, INFO_SPEC, UAVTaskGymEnv, UAVWindowGymEnv

TRACKS = [None, "offsets", "shapes", "corridor", "wind", "full"]
BODIES = ["point_mass", "quadrotor", "x500"]
EVERY = [(t, b) for t in TRACKS for b in BODIES]
SMALL = (64, 48)
FIXED = {
    "name": "fixed",
    "num_planes": 3,
    "track": [{"x": x, "openings": [{"y": 50, "z": 50, "w": 20, "h": 20}]} for x in (60, 70, 80)],
}


def make(task, body, **kwargs):
    return gymnasium.make("UAVWindow-v0", task=task, body=body, **kwargs)


def assert_contract(info: dict) -> None:
    assert list(info) == list(INFO_SPEC)
    for key, (dtype, shape) in INFO_SPEC.items():
        value = info[key]
        if shape == ():
            assert type(value) is dtype, (key, type(value))
        else:
            assert isinstance(value, np.ndarray) and value.dtype == dtype and value.shape == shape, (key, value)


def fly(env, seed=0, steps=400):
    """A seeded episode under random actions: every info it gives, the last one included."""
    env.action_space.seed(seed)
    _, info = env.reset(seed=seed)
    infos = [info]
    for _ in range(steps):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        infos.append(info)
        if term or trunc:
            break
    return infos


@pytest.mark.parametrize("task, body", EVERY)
def test_check_env_and_the_info_contract_on_every_track_and_body(task, body):
    env = make(task, body, render_mode="rgb_array", render_size=SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures
        check_env(env.unwrapped, skip_render_check=False)
    infos = fly(env)
    for info in infos:
        assert_contract(info)
    done = infos[-1]
    assert done["success"] == (done["event"] == dynamics.EVENT_SUCCESS)
    assert not any(i["success"] for i in infos[:-1]) and done["steps"] == len(infos) - 1
    frame = env.render()
    assert frame.shape == (SMALL[1], SMALL[0], 3) and frame.dtype == np.uint8
    env.close()


@pytest.mark.parametrize("task, body", EVERY)
def test_normalize_obs_both_ways(task, body):
    raw_env, norm_env = make(task, body), make(task, body, normalize_obs=True)
    assert raw_env.unwrapped.normalize_obs is False  # one default everywhere: physical units
    raw, info = raw_env.reset(seed=3)
    norm, _ = norm_env.reset(seed=3)
    assert raw_env.observation_space.contains(raw) and norm_env.observation_space.contains(norm)
    assert raw.shape == norm.shape and np.abs(norm).max() <= 5.0
    scale = getattr(raw_env.unwrapped, "_scale", None)
    if scale is None:  # the paper point mass: the raw state itself
        np.testing.assert_array_equal(raw, info["state"])
    else:
        np.testing.assert_allclose(raw, norm * scale.numpy(), rtol=1e-6)


@pytest.mark.parametrize("task, body", EVERY)
def test_ranges_default_and_an_unknown_value_is_one_line(task, body):
    assert make(task, body).unwrapped.ranges == DEFAULT_RANGES == "train"
    env = make(task, body, ranges="heldout")
    assert env.unwrapped.ranges == "heldout"
    if task is not None:
        assert env.unwrapped._env.track.ranges is env.unwrapped.task.heldout
    with pytest.raises(ValueError, match=r"^ranges='bogus' is invalid: must be one of train, heldout$"):
        make(task, body, ranges="bogus")


@pytest.mark.parametrize("task, body", EVERY)
def test_window_size_applies_on_every_track(task, body):
    env = make(task, body, window_size=30.0)
    _, info = env.reset(seed=0)
    assert info["window_size"] == 30.0
    _, info = env.reset(seed=0, options={"window_size": 44.0})
    assert info["window_size"] == 44.0
    if task is None:  # the paper track: the opening is the window size
        assert env.unwrapped.layout is None
    else:  # a level's curriculum size: the drawn openings scaled by s / 20
        assert env.unwrapped.layout[0]["x"] > 0
    with pytest.raises(ValueError, match=r"150\.0") as err:
        make(task, body, window_size=150.0)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("body", BODIES)
def test_window_size_on_a_fixed_track_is_refused_in_one_line(body):
    rule = r"^window size 30\.0 is invalid: must be 20 with task\.track"
    with pytest.raises(ValueError, match=rule):
        make(FIXED, body, window_size=30.0)
    env = make(FIXED, body)
    with pytest.raises(ValueError, match=rule):
        env.reset(options={"window_size": 30.0})
    _, info = env.reset(seed=0)
    assert info["window_size"] == 20.0 and [p["x"] for p in env.unwrapped.layout] == [60.0, 70.0, 80.0]


@pytest.mark.parametrize("task, body", [(None, "point_mass"), (None, "quadrotor"), ("offsets", "point_mass")])
def test_reset_options_are_the_same_everywhere(task, body):
    env = make(task, body)
    _, info = env.reset(seed=0, options={"state": [20.0, 45.0, 55.0, 1.0, 0.0, 0.0]})
    assert info["state"].tolist() == [20.0, 45.0, 55.0, 1.0, 0.0, 0.0]
    known = r"known: 'state', 'window_size', 'layout'$"
    with pytest.raises(ValueError, match=r"^unknown reset options \['bogus'\]; " + known):
        env.reset(options={"bogus": 1})
    track = FIXED["track"]
    if task is None:
        with pytest.raises(ValueError, match=r"layout.*needs a level of the task family"):
            env.reset(options={"layout": track})
    else:
        env.reset(seed=0, options={"layout": track})
        assert [p["x"] for p in env.unwrapped.layout] == [60.0, 70.0, 80.0]


def test_unknown_keywords_and_backends_are_refused_in_one_line():
    for task in (None, "offsets"):
        with pytest.raises(TypeError, match=r"^UAVWindow-v0 got an unexpected keyword argument 'bogus': its keywords"):
            gymnasium.make("UAVWindow-v0", task=task, bogus=1)
        with pytest.raises(ValueError, match=r"^backend='jax' is invalid: must be one of auto, numpy, torch$"):
            gymnasium.make("UAVWindow-v0", task=task, backend="jax")
        with pytest.raises(ValueError, match=r"^normalize_obs must be True or False, got 'yes'$"):
            gymnasium.make("UAVWindow-v0", task=task, normalize_obs="yes")
    with pytest.raises(ValueError, match=r"^backend='numpy' is invalid: must be torch or auto with task='offsets'"):
        gymnasium.make("UAVWindow-v0", task="offsets", backend="numpy")
    with pytest.raises(ValueError, match=r"^backend='numpy' is invalid: .*body='quadrotor'"):
        gymnasium.make("UAVWindow-v0", body="quadrotor", backend="numpy")
    assert BACKENDS == ("auto", "numpy", "torch")


def test_the_adapter_picked_per_case():
    assert type(gymnasium.make("UAVWindow-v0").unwrapped) is UAVWindowGymEnv
    assert type(gymnasium.make("UAVWindow-v0", task="paper", backend="numpy").unwrapped) is UAVWindowGymEnv
    assert type(gymnasium.make("UAVWindow-v0", backend="torch").unwrapped) is UAVTaskGymEnv
    assert type(gymnasium.make("UAVWindow-v0", body="quadrotor").unwrapped) is UAVTaskGymEnv
    assert type(gymnasium.make("UAVWindow-v0", task="offsets").unwrapped) is UAVTaskGymEnv


@pytest.mark.parametrize("normalize_obs", [False, True])
def test_the_torch_row_flies_the_paper_task_as_the_numpy_twin_bit_for_bit(normalize_obs):
    envs = [gymnasium.make("UAVWindow-v0", backend=b, normalize_obs=normalize_obs, window_size=25.0) for b in BACKENDS]
    rng = np.random.default_rng(0)
    for episode in range(4):
        outs = [env.reset(seed=episode) for env in envs]
        steps = 0
        while True:
            for (obs, info), (ref_obs, ref_info) in zip(outs[1:], outs[:1] * 2):
                assert obs.tobytes() == ref_obs.tobytes() and info.keys() == ref_info.keys()
                assert all(np.array_equal(info[k], ref_info[k]) for k in info), (info, ref_info)
            a = (rng.normal(0, 0.5, 3) + [0.5, 0, 0]).astype(np.float32)
            results = [env.step(a) for env in envs]
            assert len({(r[1], r[2], r[3]) for r in results}) == 1  # reward, terminated, truncated
            outs, steps = [(r[0], r[4]) for r in results], steps + 1
            if results[0][2] or results[0][3]:
                break
        assert steps > 5


# ------------------------------------------------------------------------------------------------
# TorchRL's GymEnv: the same reader gives the same shapes on every track and body
# ------------------------------------------------------------------------------------------------

TORCH_DTYPES = {np.int64: torch.int64, np.float64: torch.float64, np.bool_: torch.bool, np.float32: torch.float32}


@pytest.mark.parametrize("kwargs", [{}, {"task": "offsets"}, {"body": "quadrotor"}, {"task": "full", "body": "x500"}])
def test_torchrls_gymenv_reads_the_same_shapes_on_every_track_and_body(kwargs):
    from torchrl.envs import GymEnv
    from torchrl.envs.libs.gym import default_info_dict_reader

    env = GymEnv("UAVWindow-v0", **kwargs)
    env.set_info_dict_reader(default_info_dict_reader(list(INFO_SPEC)))
    env.set_seed(0)
    data = env.rollout(300)
    n = data.batch_size[0]
    for key, (dtype, shape) in INFO_SPEC.items():
        got = data["next", key]
        assert got.shape == (n, *shape) and got.dtype == TORCH_DTYPES[dtype], (key, got.shape, got.dtype)
    assert data["next", "steps"].tolist() == list(range(1, n + 1))


def test_torchrls_batched_gymenv_registers_every_info_key_of_a_level():
    """``num_envs=2`` (gymnasium's AsyncVectorEnv, TorchRL reading every info key by itself) on a level: a key
    that was not an array (the layout at reset, once) stopped it."""
    from torchrl.envs import GymEnv

    env = GymEnv("uav_snn_rl:UAVWindow-v0", num_envs=2, task="offsets")
    try:
        data = env.rollout(4)
        for key, (dtype, shape) in INFO_SPEC.items():
            assert data["next", key].shape == (2, 4, *shape) and data["next", key].dtype == TORCH_DTYPES[dtype]
    finally:
        env.close()


# ------------------------------------------------------------------------------------------------
# the contract is written in one place: docs/design.md's tables are the code's
# ------------------------------------------------------------------------------------------------


def design_section() -> str:
    text = (ROOT / "docs" / "design.md").read_text()
    return text.split("**Gymnasium env.**", 1)[1].split("\n**", 1)[0]


def test_design_md_info_table_is_the_contract():
    rows = re.findall(r"^\| `(\w+)` \| (\w+) \| `(\(.*?\))` \|", design_section(), re.M)
    documented = {key: (dtype, shape) for key, dtype, shape in rows}
    assert documented == {k: (np.dtype(d).name, str(s)) for k, (d, s) in INFO_SPEC.items()}


def test_design_md_keyword_table_names_every_keyword_of_the_adapters():
    import inspect

    from uav_snn_rl.envs.gym_env import make_gym_env

    documented = set(re.findall(r"^\| `(\w+)=", design_section(), re.M))
    named = {"task", "body", "backend"}
    for fn in (make_gym_env, UAVWindowGymEnv, UAVTaskGymEnv):
        named |= {p.name for p in inspect.signature(fn).parameters.values() if p.kind is p.POSITIONAL_OR_KEYWORD}
    assert documented == named


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_the_observation_and_the_info_state_are_separate_arrays(backend):
    env = gymnasium.make("UAVWindow-v0", backend=backend)
    obs, info = env.reset(seed=0)
    obs[:] = -1.0  # a caller writing into the observation leaves the info (and the env) alone
    assert (info["state"] != -1.0).all()
    obs, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    np.testing.assert_array_equal(obs, info["state"])
    assert not np.shares_memory(obs, info["state"])


@pytest.mark.parametrize("task, body", [(None, "point_mass"), ("offsets", "point_mass"), ("wind", "quadrotor")])
def test_an_env_spec_builds_the_same_gym_env_and_the_settings_beside_it_are_refused(task, body):
    from uav_snn_rl.envs import EnvSpec

    params = dynamics.TaskParams(max_steps=120) if body == "point_mass" else dynamics.TaskParams()
    spec = EnvSpec(params=params, task=task, body=body, ranges="heldout", window_size=30.0)
    by_spec = gymnasium.make("UAVWindow-v0", env_spec=spec)
    by_keywords = make(
        task, body, ranges="heldout", window_size=30.0, **({"max_steps": 120} if params.max_steps == 120 else {})
    )
    assert by_spec.unwrapped.env_spec == spec == by_keywords.unwrapped.env_spec
    assert type(by_spec.unwrapped) is type(by_keywords.unwrapped)
    for a, b in zip(fly(by_spec, seed=3, steps=150), fly(by_keywords, seed=3, steps=150), strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in INFO_SPEC), (a, b)
    for key, value in [
        ("task", "offsets"),
        ("body", "x500"),
        ("ranges", "train"),
        ("window_size", 20.0),
        ("v_max", 4.0),
    ]:
        with pytest.raises(ValueError, match=rf"^env_spec= sets {key} already: change it on the EnvSpec"):
            gymnasium.make("UAVWindow-v0", env_spec=spec, **{key: value})
    with pytest.raises(TypeError, match=r"^env_spec must be an EnvSpec"):
        gymnasium.make("UAVWindow-v0", env_spec={"task": "offsets"})
