"""Our modules and env inside TorchRL code we did not write: TorchRL's losses, estimators, collectors and
wrappers, torch.func transforms, pickling, ``meta`` construction, each on the native kernel and on torch's.

Each test runs a TorchRL user's code as written (TorchRL's classes, not ours) and checks its numbers against a
plain computation where there is one.
"""

from __future__ import annotations

import copy
import functools
import io
import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch.func import functional_call, grad, stack_module_state, vmap
from torchrl.data import Unbounded
from torchrl.envs import GymEnv, RewardSum, StepCounter
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.envs.utils import check_env_specs
from torchrl.objectives import A2CLoss, ReinforceLoss, TD3Loss
from torchrl.objectives.value import TDLambdaEstimator

import uav_snn_rl  # noqa: F401  (registers UAVWindow-v0)
from uav_snn_rl.envs import make_env
from uav_snn_rl.models import make_actor, make_critic, native, network_body, policy_head
from uav_snn_rl.objectives import MonteCarloReturn

KERNELS = ["torch", pytest.param("native", marks=pytest.mark.skipif(not native.available(), reason="no C compiler"))]


@functools.lru_cache(maxsize=None)
def _rollout() -> TensorDict:
    """The issue's data: 4 envs, 20-step episodes, 30 steps (so every row has a timeout and a cut), collected
    without gradient as TorchRL's tutorials do (a sampled action that carries a graph is refused by A2C)."""
    torch.manual_seed(0)
    with torch.no_grad():
        return make_env(num_envs=4, max_steps=20).rollout(30, make_actor(), break_when_any_done=False)


def rollout() -> TensorDict:
    return _rollout().clone()


def agent_pair(kernel: str, seed: int = 1):
    torch.manual_seed(seed)
    return make_actor(kernel=kernel), make_critic(kernel=kernel)


def total_loss(out: TensorDict) -> torch.Tensor:
    return sum(v for k, v in out.items() if k.startswith("loss_"))


# ------------------------------------------------------------------------------------------------
# 1. functorch transforms with gradients
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("loss_class", [A2CLoss, ReinforceLoss])
def test_torchrls_a2c_and_reinforce_with_their_default_estimators_match_across_kernels(loss_class):
    """TorchRL builds these estimators differentiable (functorch); the native kernel's gradients are the torch
    loop's to float rounding, on the same weights and data."""
    grads = {}
    for kernel in ["torch", "native"] if native.available() else ["torch"]:
        actor, critic = agent_pair(kernel)
        loss = loss_class(actor, critic)
        if loss_class is A2CLoss:
            loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        total_loss(loss(rollout())).backward()
        grads[kernel] = [p.grad.clone() for p in (*actor.parameters(), *critic.parameters())]
        assert all(torch.isfinite(g).all() for g in grads[kernel])
        assert sum(float(g.abs().sum()) for g in grads[kernel]) > 0
    for a, b in zip(grads["torch"], grads.get("native", grads["torch"])):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(a.abs().max() + 1e-12))


@pytest.mark.parametrize("kernel", KERNELS)
def test_torch_func_grad_over_functional_call_equals_autograd(kernel):
    actor, _ = agent_pair(kernel)
    head = policy_head(actor)
    obs = rollout()["observation"].reshape(-1, 6)
    params = {k: v.detach() for k, v in head.named_parameters()}

    def objective(p):
        loc, scale, _ = functional_call(head, p, (obs,))
        return loc.square().sum() + scale.sum()

    g = grad(objective)(params)
    loc, scale, _ = head(obs)
    reference = torch.autograd.grad(loc.square().sum() + scale.sum(), list(head.parameters()))
    for name, ref in zip(params, reference):
        torch.testing.assert_close(g[name], ref, rtol=1e-5, atol=1e-6 * float(ref.abs().max() + 1e-12))


@pytest.mark.parametrize("kernel", KERNELS)
def test_vmap_over_an_ensemble_of_spiking_critics_with_gradients(kernel):
    """Stacked parameters of three critics under vmap (as SACLoss's ensembles), forward and per-member
    gradients, against each critic alone; no fallback warning."""
    torch.manual_seed(2)
    critics = [make_critic(kernel=kernel) for _ in range(3)]
    params, buffers = stack_module_state(critics)
    base = copy.deepcopy(critics[0]).to("meta")
    td = rollout()[:, :8]

    def value(p, b, data):
        return functional_call(base, (p, b), (data.select("observation"),))["state_value"]

    with _no_batching_warning():
        values = vmap(value, in_dims=(0, 0, None))(params, buffers, td)
        per_member = vmap(grad(lambda p, b, data: value(p, b, data).sum()), in_dims=(0, 0, None))(params, buffers, td)
    for i, critic in enumerate(critics):
        alone = critic(td.select("observation").clone())["state_value"]
        torch.testing.assert_close(values[i], alone, rtol=1e-6, atol=1e-6)
        g = torch.autograd.grad(alone.sum(), list(critic.parameters()))
        for (name, _), ref in zip(critic.named_parameters(), g):
            torch.testing.assert_close(per_member[name][i], ref, rtol=1e-5, atol=1e-6 * float(ref.abs().max() + 1e-12))


class _no_batching_warning:
    """Inside, an op without a batching rule raises instead of taking torch's slow fallback with a warning."""

    def __enter__(self):
        self._enabled = torch._C._functorch._is_vmap_fallback_enabled()
        torch._C._functorch._set_vmap_fallback_enabled(False)
        return self

    def __exit__(self, *exc):
        torch._C._functorch._set_vmap_fallback_enabled(self._enabled)
        return False


@pytest.mark.parametrize("kernel", KERNELS)
def test_gae_vectorised_over_the_spiking_critic_needs_no_fallback(kernel):
    from torchrl.objectives.value import GAE

    _, critic = agent_pair(kernel)
    data = rollout()
    with _no_batching_warning():
        vectorised = GAE(gamma=0.99, lmbda=0.95, value_network=critic, vectorized=True)(data.clone())
    plain = GAE(gamma=0.99, lmbda=0.95, value_network=critic, deactivate_vmap=True)(data.clone())
    torch.testing.assert_close(vectorised["advantage"], plain["advantage"], rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------------------------------------
# 2. pickling and multiprocess collectors
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kernel", KERNELS)
def test_actor_and_critic_pickle_and_torch_save_round_trip(kernel):
    actor, critic = agent_pair(kernel)
    td = rollout()[:, 0].select("observation")
    for module, key in ((actor, "loc"), (critic, "state_value")):
        again = pickle.loads(pickle.dumps(module))
        buffer = io.BytesIO()
        torch.save(module, buffer)
        buffer.seek(0)
        loaded = torch.load(buffer, weights_only=False)
        expected = module(td.clone())[key]
        assert torch.equal(again(td.clone())[key], expected) and torch.equal(loaded(td.clone())[key], expected)


def test_an_old_state_dict_with_snntorch_buffers_still_loads():
    """Checkpoints written before the reference backend's neurons were built per call hold their buffers."""
    actor = make_actor()
    state = actor.state_dict()
    state["module.0.module.body._leaky.0.beta"] = torch.tensor(0.9)
    state["module.0.module.body._leaky.0.threshold"] = torch.tensor(1.0)
    actor.load_state_dict(state)  # strict: fails if the extra keys were not recognised


@pytest.mark.parametrize("kernel", KERNELS)
def test_multisync_collector_with_two_workers_runs_the_spiking_actor(kernel):
    from torchrl.collectors import MultiSyncCollector

    torch.manual_seed(3)
    actor = make_actor(kernel=kernel)
    create = functools.partial(make_env, num_envs=2, max_steps=20)
    collector = MultiSyncCollector([create, create], actor, frames_per_batch=40, total_frames=80)
    try:
        batches = [batch for batch in collector]
    finally:
        collector.shutdown()
    assert len(batches) == 2
    for batch in batches:
        assert batch.numel() == 40 and "actor_spikes" in batch.keys()
        assert torch.isfinite(batch["action"]).all() and batch["actor_spikes"].sum() > 0


# ------------------------------------------------------------------------------------------------
# 3. TorchRL's GymEnv over UAVWindow-v0
# ------------------------------------------------------------------------------------------------


def test_torchrls_gymenv_batches_our_gymnasium_env_with_an_info_reader():
    """``num_envs=2`` runs gymnasium's AsyncVectorEnv: its spawned workers know the id in its module-qualified form
    (a script that imports uav_snn_rl may use the plain one). TorchRL reads every info key by itself; a reader
    for a batched env takes specs of the batch's shape."""
    env = GymEnv("uav_snn_rl:UAVWindow-v0", num_envs=2)
    try:
        data = env.rollout(5)
        assert data.batch_size == (2, 5)
        assert data["next", "steps"].tolist() == [[1, 2, 3, 4, 5]] * 2
        assert data["next", "passed_windows"].dtype == torch.int64 and data["next", "event"].dtype == torch.int64
        spec = [Unbounded((2,), dtype=torch.int64)] * 2
        env.set_info_dict_reader(default_info_dict_reader(["passed_windows", "event"], spec=spec))
        assert env.rollout(3)["next", "event"].shape == (2, 3)
    finally:
        env.close()


def test_torchrls_gymenv_single_env_info_reader_reads_the_adapters_info():
    env = GymEnv("UAVWindow-v0")
    env.set_info_dict_reader(default_info_dict_reader(["passed_windows", "steps"]))
    data = env.rollout(6)
    assert data["next", "steps"].flatten().tolist() == [1, 2, 3, 4, 5, 6]
    assert (data["next", "passed_windows"] == 0).all()


# ------------------------------------------------------------------------------------------------
# 4. construction on meta, other dtypes
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kernel", KERNELS)
def test_meta_construction_then_to_empty_and_load_gives_the_same_actor(kernel):
    torch.manual_seed(4)
    real = make_actor(kernel=kernel)
    with torch.device("meta"):
        lazy = make_actor(kernel=kernel)
    assert all(p.is_meta for p in lazy.parameters())
    lazy.to_empty(device="cpu")
    lazy.load_state_dict(real.state_dict())
    td = rollout()[:, 0].select("observation")
    assert torch.equal(lazy(td.clone())["loc"], real(td.clone())["loc"])


@pytest.mark.parametrize("kernel", KERNELS)
def test_double_actor_runs_in_float64_and_agrees_with_float32(kernel):
    actor, critic = agent_pair(kernel)
    td = rollout()[:, 0].select("observation")
    loc32 = actor(td.clone())["loc"]
    actor64, critic64 = copy.deepcopy(actor).double(), copy.deepcopy(critic).double()
    td64 = td.clone().apply(lambda t: t.double())
    out = actor64(td64.clone())
    assert out["loc"].dtype == torch.float64 and out["action"].dtype == torch.float64
    assert critic64(td64.clone())["state_value"].dtype == torch.float64
    torch.testing.assert_close(out["loc"].float(), loc32, rtol=1e-4, atol=1e-4)  # a spike may flip near threshold
    out["loc"].sum().backward()  # the surrogate keeps float64 through the backward too
    assert all(p.grad.dtype == torch.float64 for p in actor64.parameters() if p.grad is not None)


# ------------------------------------------------------------------------------------------------
# 5. smaller habits
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("normalize_obs", [True, False])
def test_a_level_through_gymnasium_with_normalize_obs(normalize_obs):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("UAVWindow-v0", task="offsets", normalize_obs=normalize_obs)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    features = make_env(task="offsets", seed=0)  # the same features, in the TorchRL env
    assert obs.shape == env.observation_space.shape
    if normalize_obs:
        assert np.abs(obs).max() <= 5.0
    else:
        assert np.abs(obs).max() > 5.0  # lengths in box units, not divided by the box
    assert features.observation_spec["observation"].shape[-1] == obs.shape[-1]


@pytest.mark.parametrize("kernel", KERNELS)
def test_make_actor_and_critic_take_their_sizes_from_the_env(kernel):
    env = make_env(num_envs=2, task="full", seed=0)
    actor, critic = make_actor(env=env, kernel=kernel), make_critic(env=env, kernel=kernel)
    n = env.observation_spec["observation"].shape[-1]
    assert n != 6 and network_body(actor).hidden[0].in_features == n
    assert policy_head(actor).action_bound == env.transform[-1].bound
    data = env.rollout(3, actor)
    assert critic(data)["state_value"].shape == (2, 3, 1)


def test_td3_takes_the_action_spec_without_bounds():
    """The tanh scaling's raw action spec is Bounded, so TD3 needs no ``bounds=``; its smoothed target actions
    stay inside it and squash onto the env's range."""
    from torch import nn
    from torchrl.modules import ValueOperator

    env = make_env(num_envs=4, max_steps=20)
    actor = make_actor(env=env)

    class Q(nn.Module):
        def __init__(self):
            super().__init__()
            self.net = nn.Sequential(nn.Linear(9, 32), nn.Tanh(), nn.Linear(32, 1))

        def forward(self, obs, action):
            return self.net(torch.cat([obs, action], -1))

    qvalue = ValueOperator(Q(), in_keys=["observation", "action"], out_keys=["state_action_value"])
    loss = TD3Loss(actor, qvalue, action_spec=env.action_spec_unbatched)
    out = loss(rollout()[:, :10].reshape(-1))
    assert torch.isfinite(out["loss_actor"]) and torch.isfinite(out["loss_qvalue"])
    assert env.action_spec.is_in(env.action_spec.rand())


def test_torchrls_step_counter_and_reward_sum_write_what_the_env_already_writes():
    """The env's ``step_count`` and ``episode_reward`` are TorchRL's StepCounter's and RewardSum's keys with their
    meaning, so appending those transforms overwrites them with the same numbers."""

    def fly(env):
        torch.manual_seed(5)
        return env.rollout(25, lambda td: td.set("action", torch.randn(3, 3)), break_when_any_done=False)

    def with_transforms():
        env = make_env(num_envs=3, max_steps=7, seed=1)
        env.append_transform(StepCounter())
        env.append_transform(RewardSum())
        return env

    check_env_specs(with_transforms())
    own, theirs = fly(make_env(num_envs=3, max_steps=7, seed=1)), fly(with_transforms())
    for key in ("step_count", "episode_reward", ("next", "step_count"), ("next", "episode_reward")):
        assert torch.equal(own[key], theirs[key]), key
    assert own["next", "done"].any()  # the episodes ended and restarted inside the rollout


def test_monte_carlo_return_bootstraps_timeouts_as_torchrls_td1_when_asked():
    """Default: the paper's rule (a timeout ends the return). ``bootstrap_truncated=True``: TorchRL's TD(1), which
    carries V(s_{t+1}) past a truncated step; ``time_dim`` and ``shifted`` as TorchRL's estimators take them."""
    torch.manual_seed(6)
    critic = make_critic()
    data = rollout()
    assert data["next", "truncated"].any()
    td1 = TDLambdaEstimator(gamma=0.97, lmbda=1.0, value_network=critic, deactivate_vmap=True)(data.clone())
    ours = MonteCarloReturn(gamma=0.97, value_network=critic, average_adv=False, bootstrap_truncated=True)
    mc = ours(data.clone())
    torch.testing.assert_close(mc["value_target"], td1["value_target"], rtol=1e-5, atol=1e-4)
    paper = MonteCarloReturn(gamma=0.97, value_network=critic, average_adv=False)(data.clone())
    truncated = data["next", "truncated"] & ~data["next", "terminated"]
    assert not torch.allclose(paper["value_target"][truncated], mc["value_target"][truncated])
    shifted = MonteCarloReturn(
        gamma=0.97, value_network=critic, average_adv=False, bootstrap_truncated=True, shifted=True
    )(data.clone())
    torch.testing.assert_close(shifted["value_target"], mc["value_target"], rtol=0, atol=1e-6)
    time_first = MonteCarloReturn(
        gamma=0.97, value_network=critic, average_adv=False, bootstrap_truncated=True, time_dim=0
    )(data.clone().transpose(0, 1))
    assert torch.equal(time_first["value_target"].transpose(0, 1), mc["value_target"])
