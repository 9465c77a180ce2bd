"""uav_snn_rl.load_policy: a checkpoint's policy as one callable, what its env returns -> the body's action, on
the paper point mass, a level and the quadrotor (issue 40, point 1); the README's snippet flies each."""

import re

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type

import uav_snn_rl
from tests.conftest import ROOT, _short_run_defaults
from uav_snn_rl.checkpoint import load_checkpoint, save_checkpoint
from uav_snn_rl.envs import make_env
from uav_snn_rl.envs.config import EnvConfig
from uav_snn_rl.models import make_actor


@pytest.fixture
def checkpoint(tmp_path):
    torch.manual_seed(0)
    model = {"name": "snn", "head_reset": "none", "squash_mean": False}
    actor = make_actor(OmegaConf.create(model))
    path = tmp_path / "final.pt"
    save_checkpoint(
        path,
        {
            "model_config": model,
            "env_config": OmegaConf.to_container(OmegaConf.structured(EnvConfig)),
            "actor": actor.state_dict(),
        },
    )
    return path, actor


def test_the_policy_is_the_actors_mean_through_the_envs_own_transforms(checkpoint):
    path, actor = checkpoint
    policy = uav_snn_rl.load_policy(str(path))
    assert policy.deterministic and policy.params.action_bound == 0.7 and policy.model_config["name"] == "snn"
    env = make_env(num_envs=8, seed=1)
    td = env.reset()
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        expected = 0.7 * torch.tanh(actor(TensorDict({"observation": td["observation"]}, [8]))["action"])
    raw = td["state"]
    torch.testing.assert_close(policy(raw), expected, rtol=0, atol=0)  # batched torch
    single = policy(raw[3].numpy())  # one numpy state
    assert isinstance(single, np.ndarray) and single.shape == (3,)
    np.testing.assert_array_equal(single, expected[3].numpy())


def test_the_policy_flies_the_gymnasium_env_and_sees_the_next_window(checkpoint):
    path, _ = checkpoint
    policy = uav_snn_rl.load_policy(str(path))
    env = gym.make("UAVWindow-v0")
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
    assert env.action_space.contains(policy(obs).astype(np.float32))
    # past the first plane the target is the second window, as in the env's own observation
    planes = policy.params.planes
    state = np.array([planes[0] + 1.0, 50.0, 50.0, 1.0, 0.0, 0.0], dtype=np.float32)
    behind = np.array([planes[0] - 1.0, 50.0, 50.0, 1.0, 0.0, 0.0], dtype=np.float32)
    box = policy.params.box
    assert policy.observation(state)[0, 0] == pytest.approx((planes[1] - state[0]) / box)
    assert policy.observation(behind)[0, 0] == pytest.approx((planes[0] - behind[0]) / box)


def test_bad_states_are_rejected(checkpoint):
    policy = uav_snn_rl.load_policy(str(checkpoint[0]))
    with pytest.raises(ValueError, match=r"reads the raw state .*: shape \[6\] or \[B, 6\], got \(5,\)"):
        policy(np.zeros(5))


# ------------------------------------------------------------------------------ every kind of checkpoint


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A paper point-mass, a level, a quadrotor and an x500 checkpoint, each trained once (tiny) by the training
    command's own ``run``, as tests/test_env_spec.py trains them."""
    from tests.test_env_spec import KINDS, _compose
    from uav_snn_rl.cli.train import run

    root = tmp_path_factory.mktemp("kinds")
    out = {}
    for kind, overrides in {**KINDS, "x500": (*KINDS["quadrotor"], "body=x500")}.items():
        run(_compose("config", *_short_run_defaults(overrides)), str(root / kind))
        out[kind] = str(root / kind / "checkpoints" / "final.pt")
    return out


KIND_FACTS = {  # kind -> (observation width, action dim, action bound, what it reads)
    "paper": (6, 3, 0.7, "raw state"),
    "offsets": (21, 3, 0.7, "features in physical units"),
    "quadrotor": (22, 4, 1.0, "features in physical units"),
    "x500": (22, 4, 1.0, "features in physical units"),
}


def _readme_snippet() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Use a trained policy") :]
    return re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)


@pytest.mark.parametrize("kind", KIND_FACTS)
def test_the_readmes_snippet_flies_every_kind_of_checkpoint(trained, kind):
    """The README's own lines (read from README.md), on each checkpoint, then its flights to their end: the
    body's action within its bound on every step (tiny checkpoints: shapes and bounds, not success)."""
    width, dim, bound, reads = KIND_FACTS[kind]
    snippet = _readme_snippet()
    assert '"RUN/checkpoints/final.pt"' in snippet
    scope: dict = {}
    exec(compile(snippet.replace("RUN/checkpoints/final.pt", trained[kind]), "README.md", "exec"), scope)
    policy, env, obs = scope["policy"], scope["env"], scope["obs"]
    assert (policy.observation_width, policy.action_dim, policy.action_bound) == (width, dim, bound)
    assert reads in policy.expects and obs.shape == (width,)
    assert env.action_space.shape == (dim,) and float(env.action_space.high.max()) == pytest.approx(bound)
    flights = 0
    for episode in range(3):
        obs, info = env.reset(seed=episode)
        for _ in range(1000):
            action = policy(obs)
            assert action.shape == (dim,) and np.abs(action).max() <= bound
            assert env.action_space.contains(action.astype(np.float32))
            obs, reward, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                flights += 1
                break
    assert flights == 3
    env.close()


@pytest.mark.parametrize("kind", KIND_FACTS)
def test_the_torchrl_tensordict_and_the_normalised_view_are_read_once(trained, kind):
    """On the TorchRL env: ``policy(features or state)`` (physical units), ``normalized=True`` on the env's
    ``observation`` and ``policy.act`` on its tensordict give one action (no second normalisation)."""
    policy = uav_snn_rl.load_policy(trained[kind])
    seen = uav_snn_rl.load_policy(trained[kind], normalized=True)
    assert seen.normalized and "normalised" in seen.expects and seen.env_kwargs["normalize_obs"] is True
    env = policy.spec.evaluation().make_env(num_envs=4, seed=3)
    td = env.rollout(7, policy.act, break_when_any_done=False)[:, -1]["next"]
    physical = td["state"] if kind == "paper" else td["features"]
    expected = policy.action_bound * torch.tanh(policy.act(td.clone())["action"])
    torch.testing.assert_close(policy(physical), expected, rtol=0, atol=1e-6)
    torch.testing.assert_close(seen(td["observation"]), expected, rtol=0, atol=0)


@pytest.mark.parametrize("kind", ["paper", "quadrotor"])
def test_the_gymnasium_normalised_view_flies_as_the_physical_one(trained, kind):
    """``gym.make(..., normalize_obs=True)`` with ``load_policy(CK, normalized=True)`` flies the very flight the
    default (physical units) flies: the normalised observation is not normalised again."""
    physical = uav_snn_rl.load_policy(trained[kind])
    seen = uav_snn_rl.load_policy(trained[kind], normalized=True)
    paths = []
    for policy in (physical, seen):
        env = gym.make("UAVWindow-v0", **policy.env_kwargs)
        assert env.unwrapped.normalize_obs is policy.normalized
        obs, info = env.reset(seed=5)
        path = [info["state"]]
        for _ in range(30):
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            path.append(info["state"])
            if terminated or truncated:
                break
        paths.append(np.stack(path))
    np.testing.assert_allclose(paths[0], paths[1], atol=1e-5)


def test_a_wrong_width_and_a_stateful_checkpoint_are_refused_in_one_line(trained, tmp_path):
    policy = uav_snn_rl.load_policy(trained["quadrotor"])
    with pytest.raises(ValueError, match=r"^the policy reads the env's features in physical units \(22 values") as err:
        policy(np.zeros((2, 17)))
    assert "\n" not in str(err.value)
    data = load_checkpoint(trained["offsets"])
    data["model_config"] = {**data["model_config"], "memory": "membrane"}
    path = tmp_path / "memory.pt"
    save_checkpoint(path, data)
    with pytest.raises(ValueError, match=r"model.memory='membrane': load_policy flies stateless actors only") as err:
        uav_snn_rl.load_policy(str(path))
    assert "\n" not in str(err.value)


def test_load_actor_is_exported_beside_load_policy(trained):
    actor, spec, data = uav_snn_rl.load_actor(trained["quadrotor"])
    assert spec.body == "quadrotor" and spec.action_bound == 1.0 and not actor.training and "actor" in data


@pytest.mark.slow
def test_the_readmes_snippet_flies_a_trained_point_mass(tmp_path):
    """Learning check (minutes): a fast-preset SNN (245,760 frames: 100% of 200 deterministic evaluations when
    this test was written) flies >= 18 of 20 gymnasium episodes through the README's lines, in physical units
    and in the normalised view (``normalized=True`` with ``normalize_obs=True``: no second normalisation)."""
    from tests.test_env_spec import _compose
    from uav_snn_rl.cli.train import run

    overrides = ("experiment=fast", "train.max_frames=245760", "train.eval_every=0", "train.eval_episodes=200")
    overrides += ("logger=none", "train.progress=false", "train.report=false")
    run(_compose("config", *_short_run_defaults(overrides)), str(tmp_path))
    ck = str(tmp_path / "checkpoints" / "final.pt")
    for normalized in (False, True):
        snippet = _readme_snippet().replace('"RUN/checkpoints/final.pt"', f'"{ck}", normalized={normalized}')
        scope: dict = {}
        exec(compile(snippet, "README.md", "exec"), scope)
        policy, env = scope["policy"], scope["env"]
        assert env.unwrapped.normalize_obs is normalized
        wins = 0
        for episode in range(20):
            obs, info = env.reset(seed=100 + episode)
            terminated = truncated = False
            while not (terminated or truncated):
                obs, reward, terminated, truncated, info = env.step(policy(obs))
            wins += bool(info["success"])
        assert wins >= 18, (normalized, wins)
