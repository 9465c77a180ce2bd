"""uav_snn_rl.load_policy: a checkpoint's policy as one callable, raw state -> env action."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type

import uav_snn_rl
from uav_snn_rl.checkpoint import save_checkpoint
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
    with pytest.raises(ValueError, match=r"shape \[6\] or \[B, 6\]"):
        policy(np.zeros(5))
