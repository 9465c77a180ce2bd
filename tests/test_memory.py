"""The stateful spiking actor (``model.memory``): TorchRL's recurrent conventions, sequence = step by step, the
native kernels = the torch loop, and ``model.memory=none`` = the memoryless actor it always was."""

from __future__ import annotations

import copy
import functools
import io
import pickle

import pytest
import torch
from tensordict import TensorDict
from torch.func import functional_call, grad
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import ClipPPOLoss

from uav_snn_rl.envs import make_env
from uav_snn_rl.models import (
    SpikingBody,
    SpikingMemoryModule,
    StatefulSpikingBody,
    make_actor,
    make_agent,
    make_critic,
    memory_transforms,
    native,
    network_body,
)
from uav_snn_rl.models.config import model_config

VARIANTS = ["membrane", "recurrent", "adaptive"]
KERNELS = ["torch", pytest.param("native", marks=pytest.mark.skipif(not native.available(), reason="no C compiler"))]
OUTPUTS = ["loc", "scale", "actor_spikes"]


def stateful_actor(memory: str, kernel: str = "torch", seed: int = 0, **cfg):
    torch.manual_seed(seed)
    return make_actor({"memory": memory, **cfg}, kernel=kernel)


def state_keys(actor) -> list:
    return next(m for m in actor.modules() if isinstance(m, SpikingMemoryModule)).state_keys


@functools.lru_cache(maxsize=None)
def _rollout(memory: str, kernel: str, num_steps: int = 20) -> TensorDict:
    """3 envs, 8-step episodes, 20 steps: every row restarts twice (is_init mid-sequence), collected step by step
    without gradient (TorchRL's sequential mode), as a collector does."""
    actor = stateful_actor(memory, kernel, num_steps=num_steps)
    env = make_env(num_envs=3, max_steps=8).append_transform(memory_transforms(actor))
    torch.manual_seed(1)
    with torch.no_grad():
        return env.rollout(20, actor, break_when_any_done=False)


def rollout(memory: str, kernel: str = "torch", num_steps: int = 20) -> TensorDict:
    return _rollout(memory, kernel, num_steps).clone()


def inputs_only(data: TensorDict) -> TensorDict:
    return data.exclude(*OUTPUTS, "action", "action_log_prob", ("next", "recurrent_state"))


# ------------------------------------------------------------------------------------------------
# model.memory=none: exactly the memoryless actor


def test_memory_none_builds_the_memoryless_actor_and_critic_with_the_same_parameters():
    torch.manual_seed(0)
    default = make_agent()
    torch.manual_seed(0)
    none = make_agent({"memory": "none"})
    for a, b in ((default.actor, none.actor), (default.critic, none.critic)):
        sa, sb = a.state_dict(), b.state_dict()
        assert list(sa) == list(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert type(none.actor_body) is SpikingBody and type(none.critic_body) is SpikingBody
    assert list(none.actor.in_keys) == ["observation"]
    assert not any(isinstance(m, SpikingMemoryModule) for m in none.actor.modules())
    assert len(memory_transforms(none.actor)) == 0


@pytest.mark.parametrize("memory", VARIANTS)
def test_a_stateful_actor_draws_the_memoryless_layers_initial_values_and_its_critic_is_memoryless(memory):
    torch.manual_seed(0)
    base = make_actor().state_dict()
    stateful = stateful_actor(memory).state_dict()
    assert all(torch.equal(stateful[k], v) for k, v in base.items())
    extra = sorted(set(stateful) - set(base))
    recurrent = ["module.0.module.body.recurrent.0", "module.0.module.body.recurrent.1"]
    assert extra == (recurrent if memory == "recurrent" else [])
    assert type(network_body(make_critic({"memory": memory}))) is SpikingBody


def test_a_bad_memory_setting_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"^model.memory='gru' is invalid: must be one of none, membrane, recurrent"):
        model_config({"memory": "gru"})
    with pytest.raises(ValueError, match=r"^model.adapt_decay=1.0 is invalid: must be in \[0, 1\)$"):
        model_config({"memory": "adaptive", "adapt_decay": 1.0})
    with pytest.raises(ValueError, match="model.memory=membrane needs model.name=snn"):
        make_actor({"name": "ann", "memory": "membrane"})
    with pytest.raises(ValueError, match="model.memory=membrane needs model.backend=fused"):
        make_actor({"memory": "membrane", "backend": "snntorch"})


# ------------------------------------------------------------------------------------------------
# the carried state: from rest, reset at is_init, carried otherwise


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("memory", VARIANTS)
def test_a_decision_from_rest_is_the_memoryless_decision_bit_for_bit(memory, kernel):
    """From the zero state (an episode's first decision) membrane computes the memoryless body's numbers, and so
    do recurrent with zero recurrent weights and adaptive with zero strength (their previous-step spikes act
    within a decision too); a carried state changes them."""
    torch.manual_seed(0)
    memoryless = make_actor(kernel=kernel)
    actor = stateful_actor(memory, kernel, adapt_strength=0.0)
    for weight in network_body(actor).recurrent:
        weight.data.zero_()
    obs = torch.randn(5, 6)
    with torch.no_grad():
        ref = memoryless.module[0](TensorDict({"observation": obs}, [5]))
        out = actor.module[0](TensorDict({"observation": obs, "is_init": torch.ones(5, 1, dtype=torch.bool)}, [5]))
        for key in OUTPUTS:
            assert torch.equal(out[key], ref[key])
        again = actor.module[0](out.exclude(*OUTPUTS).update({"is_init": torch.zeros(5, 1, dtype=torch.bool)}))
        again = actor.module[0](again.update({k: again[("next", *k)] for k in state_keys(actor)}))
    assert not torch.equal(again["loc"], ref["loc"])


@pytest.mark.parametrize("memory", VARIANTS)
def test_the_state_is_zeroed_where_is_init_and_carried_elsewhere(memory):
    actor = stateful_actor(memory)
    module = actor.module[0]
    obs = torch.randn(4, 6)
    state = {k: torch.rand(4, n) * 1.5 for k, n in zip(state_keys(actor), module.module.body.state_sizes)}
    is_init = torch.tensor([[True], [False], [True], [False]])
    with torch.no_grad():
        out = module(TensorDict({"observation": obs, "is_init": is_init, **state}, [4]))
        rest = module(TensorDict({"observation": obs, "is_init": torch.ones(4, 1, dtype=torch.bool)}, [4]))
        kept = module(TensorDict({"observation": obs, "is_init": torch.zeros(4, 1, dtype=torch.bool), **state}, [4]))
    for key in ["loc", *(("next", *k) for k in state_keys(actor))]:
        assert torch.equal(out[key][[0, 2]], rest[key][[0, 2]]) and torch.equal(out[key][[1, 3]], kept[key][[1, 3]])
    assert not torch.equal(rest["loc"][[1, 3]], kept["loc"][[1, 3]])
    with pytest.raises(KeyError, match="needs 'is_init': append memory_transforms"):
        module(TensorDict({"observation": obs, **state}, [4]))
    with pytest.raises(KeyError, match="needs 'is_init'"):
        module(TensorDict({"observation": obs}, [4]))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("memory", VARIANTS)
def test_a_rollout_carries_the_state_between_steps_and_zeroes_it_at_each_episode_start(memory, kernel):
    data = rollout(memory, kernel)
    is_init = data["is_init"].squeeze(-1)
    assert is_init[:, 0].all() and is_init[:, 1:].any(), "the rollout must restart episodes mid-sequence"
    for key in state_keys(stateful_actor(memory, kernel)):
        stored, produced = data[key], data[("next", *key)]
        assert (stored[is_init] == 0).all() and produced.abs().sum() > 0
        carried = ~is_init[:, 1:]
        assert torch.equal(stored[:, 1:][carried], produced[:, :-1][carried])


@pytest.mark.parametrize("kernel", KERNELS)
def test_torchrls_collector_carries_the_state_across_steps_and_batches(kernel):
    from torchrl.collectors import Collector

    actor = stateful_actor("membrane", kernel)
    env = make_env(num_envs=2, max_steps=7).append_transform(memory_transforms(actor))
    collector = Collector(env, actor, frames_per_batch=20, total_frames=40)
    try:
        first, second = list(collector)
    finally:
        collector.shutdown()
    key = state_keys(actor)[0]
    for batch in (first, second):
        is_init = batch["is_init"].squeeze(-1)
        assert (batch[key][is_init] == 0).all()
        carried = ~is_init[:, 1:]
        assert torch.equal(batch[key][:, 1:][carried], batch[("next", *key)][:, :-1][carried])
    across = ~second["is_init"][:, 0, 0]  # episodes running on from the first batch into the second
    assert across.any() and torch.equal(second[key][:, 0][across], first[("next", *key)][:, -1][across])


# ------------------------------------------------------------------------------------------------
# recurrent mode: a [B, L] sequence is the step-by-step rollout


@pytest.mark.parametrize("grad", [False, True])
@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize(("memory", "num_steps"), [*((m, 20) for m in VARIANTS), ("membrane", 5)])
def test_recurrent_mode_over_a_sequence_is_the_step_by_step_rollout(memory, num_steps, kernel, grad):
    """The rollout's outputs and next states, recomputed in recurrent mode from the stored first state and
    is_init (resets mid-sequence), bit for bit, with or without gradient (the loss's path); T=5 as well."""
    data = rollout(memory, kernel, num_steps)
    actor = stateful_actor(memory, kernel, num_steps=num_steps)
    with torch.set_grad_enabled(grad), set_recurrent_mode(True):
        again = actor(inputs_only(data))
    for key in [*OUTPUTS, "action_log_prob", *(("next", *k) for k in state_keys(actor))]:
        if key == "action_log_prob":
            continue  # the action is sampled again; its log-prob under the same loc and scale is checked below
        assert torch.equal(again[key], data[key]), key
    dist = actor.get_dist(again)
    assert torch.equal(dist.log_prob(data["action"]), data["action_log_prob"])


def test_set_recurrent_mode_and_the_default_mode_agree():
    data = rollout("membrane")
    module = stateful_actor("membrane").module[0]
    with torch.no_grad():
        a = module.set_recurrent_mode(True)(inputs_only(data))
        with set_recurrent_mode(True):
            b = module(inputs_only(data))
        step = module(inputs_only(data)[:, 0])  # sequential: any batch shape, one decision each
    assert torch.equal(a["loc"], b["loc"]) and torch.equal(step["loc"], data["loc"][:, 0])
    assert module.set_recurrent_mode(True).module is module.module and not module.recurrent_mode


@pytest.mark.parametrize("memory", VARIANTS)
def test_gradient_flows_back_through_the_carried_state_and_stops_at_an_episode_start(memory):
    """Recurrent mode back-propagates through time: an action depends on the episode's earlier observations,
    never on the previous episode's (the reset at is_init cuts the graph) nor on another row's."""
    data = inputs_only(rollout(memory))
    is_init = data["is_init"].squeeze(-1)
    row, start = 0, int(is_init[0, 1:].nonzero()[0]) + 1  # the row's second episode starts at `start`
    obs = data["observation"].clone().requires_grad_()
    with set_recurrent_mode(True):
        loc = stateful_actor(memory)(data.set("observation", obs))["loc"]
    (late,) = torch.autograd.grad(loc[row, start - 1].sum(), obs, retain_graph=True)
    (next_episode,) = torch.autograd.grad(loc[row, start + 2].sum(), obs)
    assert late[row, start - 3].abs().sum() > 0 and late[row, start - 1].abs().sum() > 0
    assert next_episode[row, start].abs().sum() > 0
    assert torch.equal(next_episode[row, :start], torch.zeros_like(next_episode[row, :start]))
    for g in (late, next_episode):
        assert torch.equal(g[1:], torch.zeros_like(g[1:]))


# ------------------------------------------------------------------------------------------------
# native kernels = torch loop, TorchRL citizenship


@pytest.mark.skipif(not native.available(), reason="no C compiler")
@pytest.mark.parametrize("memory", VARIANTS)
def test_the_native_actor_is_the_torch_loop_from_a_nonzero_state(memory):
    """The native actor (the row-by-row kernels with the state in and out) against kernel=torch from a carried
    state: the same numbers to float rounding (the synapses sum in another order); and the native kernel against
    the loop the native actor trains with (event-driven synapses) bit for bit."""
    data = inputs_only(rollout(memory))[:, 5]  # carried states from the rollout
    torch_actor, native_actor = stateful_actor(memory, "torch"), stateful_actor(memory, "native")
    with torch.no_grad():
        ref, out = torch_actor.module[0](data.clone()), native_actor.module[0](data.clone())
        body, state = network_body(native_actor), tuple(data[k] for k in state_keys(native_actor))
    assert any(s.abs().sum() > 0 for s in state)
    for key in ["loc", *(("next", *k) for k in state_keys(native_actor))]:
        torch.testing.assert_close(out[key], ref[key], rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # the row-by-row kernel, and the loop training runs (with and without gradient)
        row = body.step(data["observation"], state)
        layered = body._step_torch(data["observation"], state)
    trained = body._step_torch(data["observation"], state)
    for other in (layered, trained):
        assert all(torch.equal(x, y) for x, y in zip([row[0], row[1], *row[2]], [other[0], other[1], *other[2]]))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("memory", VARIANTS)
def test_the_stateful_actor_pickles_and_builds_on_meta(memory, kernel):
    actor = stateful_actor(memory, kernel)
    td = inputs_only(rollout(memory))[:, 3]
    expected = actor.module[0](td.clone())["loc"]
    buffer = io.BytesIO()
    torch.save(actor, buffer)
    buffer.seek(0)
    for again in (pickle.loads(pickle.dumps(actor)), torch.load(buffer, weights_only=False)):
        assert torch.equal(again.module[0](td.clone())["loc"], expected)
    with torch.device("meta"):
        lazy = make_actor({"memory": memory}, kernel=kernel)
    assert all(p.is_meta for p in lazy.parameters())
    lazy.to_empty(device="cpu")
    lazy.load_state_dict(actor.state_dict())
    assert torch.equal(lazy.module[0](td.clone())["loc"], expected)


@pytest.mark.parametrize("memory", VARIANTS)
def test_check_env_specs_with_init_tracker_and_the_primer(memory):
    actor = stateful_actor(memory)
    primer = next(m for m in actor.modules() if isinstance(m, SpikingMemoryModule)).make_tensordict_primer()
    check_env_specs(TransformedEnv(make_env(num_envs=2, max_steps=6), Compose(InitTracker(), primer)))
    env = make_env(num_envs=2, max_steps=6).append_transform(memory_transforms(actor))
    check_env_specs(env)
    reset = env.reset()
    sizes = network_body(actor).state_sizes
    assert all(torch.equal(reset[k], torch.zeros(2, n)) for k, n in zip(state_keys(actor), sizes))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("memory", VARIANTS)
def test_clip_ppo_loss_forward_and_backward_over_a_batch_of_sequences(memory, kernel):
    """ClipPPOLoss enters recurrent mode itself: on the [B, L] rollout the policy it recomputes is the one that
    acted (ratio 1 exactly), and every actor parameter gets a finite gradient, through the carried state."""
    data = rollout(memory, kernel)
    torch.manual_seed(2)
    data["advantage"] = torch.randn(*data.shape, 1)
    data["value_target"] = torch.randn(*data.shape, 1)
    actor = stateful_actor(memory, kernel)
    torch.manual_seed(3)
    loss = ClipPPOLoss(actor, make_critic(kernel=kernel), functional=False)
    out = loss(data)
    assert float(out["kl_approx"]) == 0.0 and float(out["clip_fraction"]) == 0.0
    (out["loss_objective"] + out["loss_entropy"] + out["loss_critic"]).backward()
    for name, p in actor.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_memory_transforms_give_init_tracker_and_the_primer():
    transforms = memory_transforms(stateful_actor("adaptive"))
    assert [type(t).__name__ for t in transforms] == ["InitTracker", "TensorDictPrimer"]
    assert isinstance(network_body(stateful_actor("adaptive")), StatefulSpikingBody)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("memory", ["membrane", "adaptive"])
def test_torch_func_grad_through_a_sequence_equals_autograd(memory, kernel):
    """torch.func.grad over functional_call of the stateful module on a [B, L] sequence (back-propagation through
    the carried state, through the native kernels for membrane) equals autograd's."""
    module = stateful_actor(memory, kernel).module[0]
    data = inputs_only(rollout(memory, kernel))[:, :6]
    params = {k: v.detach() for k, v in module.named_parameters()}

    def objective(p):
        with set_recurrent_mode(True):
            out = functional_call(module, p, (data.clone(),))
        return out["loc"].square().sum() + out["scale"].sum()

    g = grad(objective)(params)
    with set_recurrent_mode(True):
        out = module(data.clone())
    reference = torch.autograd.grad(out["loc"].square().sum() + out["scale"].sum(), list(module.parameters()))
    assert reference[0].abs().max() > 0 and reference[2].abs().max() > 0  # the hidden layers' weights
    for name, ref in zip(params, reference):
        torch.testing.assert_close(g[name], ref, rtol=1e-5, atol=1e-6 * float(ref.abs().max()))


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_double_stateful_actor_runs_in_float64_and_agrees_with_float32(kernel):
    actor = stateful_actor("membrane", kernel)
    data = inputs_only(rollout("membrane", kernel))[:, :6]
    with set_recurrent_mode(True):
        loc32 = actor(data.clone())["loc"]
        actor64 = copy.deepcopy(actor).double()
        out = actor64(data.clone().apply(lambda t: t.double() if t.is_floating_point() else t))
    assert out["loc"].dtype == torch.float64 and out[("next", *state_keys(actor)[0])].dtype == torch.float64
    torch.testing.assert_close(out["loc"].float(), loc32, rtol=1e-4, atol=1e-4)


@pytest.mark.skipif(not native.available(), reason="no C compiler")
def test_multisync_collector_with_two_workers_runs_the_stateful_actor():
    from torchrl.collectors import MultiSyncCollector

    actor = stateful_actor("membrane", "native")

    create = functools.partial(_env_with_memory, actor=actor)
    collector = MultiSyncCollector([create, create], actor, frames_per_batch=40, total_frames=80)
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    key = state_keys(actor)[0]
    for batch in batches:
        assert batch.numel() == 40 and batch[("next", *key)].abs().sum() > 0
        assert (batch[key][batch["is_init"].squeeze(-1)] == 0).all()


def _env_with_memory(actor):
    return make_env(num_envs=2, max_steps=7).append_transform(memory_transforms(actor))
