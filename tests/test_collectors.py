"""The paper collector's lean loop returns what ``env.rollout`` returns."""

import pytest
import torch
from omegaconf import OmegaConf

from uav_snn_rl.envs import make_env
from uav_snn_rl.models import make_actor
from uav_snn_rl.training.collectors import EpisodeCollector


def episodes(model: str, lean: bool, compile_dynamics: bool = False, n: int = 3, task=None):
    torch.manual_seed(0)
    env = make_env(seed=3, task=task)
    actor = make_actor(OmegaConf.create({"name": model}), env=env)
    torch.manual_seed(5)
    collector = EpisodeCollector(env, actor, lambda e: 40.0 - 10 * e, lean=lean, compile_dynamics=compile_dynamics)
    assert collector.lean == lean
    return [collector.collect_one() for _ in range(n)]


@pytest.mark.parametrize("model, task", [("snn", None), ("ann", None), ("snn", "offsets"), ("ann", "full")])
def test_lean_episode_loop_is_bit_equal_to_env_rollout(model, task):
    # every level runs the same lean loop as the paper task (full: walls, wind, delay and sensor noise)
    for lean, ref in zip(episodes(model, True, task=task), episodes(model, False, task=task)):
        assert set(lean.keys(True, True)) == set(ref.keys(True, True))
        assert lean.batch_size == ref.batch_size and ref.shape[1] > 1
        for key in ref.keys(True, True):
            assert lean[key].dtype == ref[key].dtype and torch.equal(lean[key], ref[key]), key


def test_compiled_dynamics_give_the_same_episodes():
    for fast, ref in zip(episodes("ann", True, compile_dynamics=True, n=2), episodes("ann", False, n=2)):
        assert fast.batch_size == ref.batch_size
        for key in ref.keys(True, True):
            if ref[key].is_floating_point():
                torch.testing.assert_close(fast[key], ref[key], rtol=1e-5, atol=1e-5, msg=str(key))
            else:
                assert torch.equal(fast[key], ref[key]), key


def test_other_policies_fall_back_to_env_rollout():
    from tensordict.nn import TensorDictModule

    env = make_env(seed=0)
    policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 3), in_keys=["observation"], out_keys=["action"])
    collector = EpisodeCollector(env, policy, lean=True)
    assert not collector.lean
    data = collector.collect_one()
    assert bool(data["next", "done"][0, -1])


def test_deterministic_interaction_uses_the_mean_as_env_rollout_does():
    from tensordict.nn import InteractionType, set_interaction_type

    torch.manual_seed(0)
    actor = make_actor(OmegaConf.create({"name": "ann"}))
    collector = EpisodeCollector(make_env(seed=3), actor, lean=True)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        data = collector.collect_one()
    assert torch.equal(data["action"], data["loc"])
