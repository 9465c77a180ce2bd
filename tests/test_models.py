"""Spiking modules: exact snnTorch dynamics, actor/critic contracts, reuse in another TorchRL graph."""

import math

import pytest
import snntorch as snn
import torch
from snntorch import surrogate
from tensordict import TensorDict

from uav_snn_rl.models import make_actor, make_critic, native, policy_head
from uav_snn_rl.models.lif import FastSigmoid, StraightThroughFastSigmoid
from uav_snn_rl.models.spiking import SpikingBody


def snntorch_loop(body: SpikingBody, obs: torch.Tensor, head_reset: str = "subtract"):
    """An independent step-by-step snnTorch implementation, as the paper's reference code writes it."""
    grad = surrogate.fast_sigmoid(slope=25)
    leaky = [
        snn.Leaky(
            beta=body.beta,
            threshold=body.threshold,
            spike_grad=grad,
            reset_mechanism="subtract" if i < 2 else head_reset,
        )
        for i in range(4)
    ]
    mems = [lk.init_leaky() for lk in leaky]
    counts = [torch.zeros(obs.shape[0]), torch.zeros(obs.shape[0])]
    for _ in range(body.num_steps):
        s1, mems[0] = leaky[0](body.hidden[0](obs), mems[0])
        s2, mems[1] = leaky[1](body.hidden[1](s1), mems[1])
        _, mems[2] = leaky[2](body.heads[0](s2), mems[2])
        _, mems[3] = leaky[3](body.heads[1](s2), mems[3])
        counts[0] = counts[0] + s1.sum(-1)
        counts[1] = counts[1] + s2.sum(-1)
    return torch.cat([mems[2], mems[3]], -1), torch.stack(counts, -1)


KERNELS = ["torch", pytest.param("native", marks=pytest.mark.skipif(not native.available(), reason="no C compiler"))]


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("beta,threshold,steps", [(0.9, 1.0, 20), (0.8, 1.0, 5), (0.95, 0.7, 10)])
def test_fused_lif_equals_snntorch_leaky(beta, threshold, steps, kernel):
    torch.manual_seed(1)
    body = SpikingBody(head_sizes=(3, 3), num_steps=steps, beta=beta, threshold=threshold, kernel=kernel)
    assert_matches_snntorch(body, torch.randn(64, 6) * 3)


def assert_matches_snntorch(body: SpikingBody, obs: torch.Tensor, head_reset: str = "subtract") -> torch.Tensor:
    """Spike counts exactly, outputs and every parameter's gradient to float rounding; returns the output."""
    out, counts = body(obs)
    ref_out, ref_counts = snntorch_loop(body, obs, head_reset=head_reset)
    assert counts.sum() > 0, "the test input must make neurons spike"
    torch.testing.assert_close(counts, ref_counts, rtol=0, atol=0)
    torch.testing.assert_close(out, ref_out, rtol=1e-6, atol=1e-6)
    g = torch.autograd.grad(out.square().sum(), list(body.parameters()))
    g_ref = torch.autograd.grad(ref_out.square().sum(), list(body.parameters()))
    for a, b in zip(g, g_ref):
        assert b.abs().max() > 0
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))
    return out


@pytest.mark.parametrize("kernel", KERNELS)
def test_leaky_integrator_heads_equal_snntorch_without_reset(kernel):
    """model.head_reset=none: the output heads are snnTorch Leaky(reset_mechanism="none"), in value and gradient,
    and their read-out is no longer held near the threshold."""
    torch.manual_seed(1)
    body = SpikingBody(head_sizes=(3, 3), kernel=kernel, head_reset="none")
    obs = torch.randn(64, 6) * 3
    out = assert_matches_snntorch(body, obs, head_reset="none")
    paper_out, _ = snntorch_loop(body, obs)  # the same weights with the paper's firing heads
    assert out.max() > paper_out.max() + 1.0
    with torch.no_grad():
        torch.testing.assert_close(body(obs)[0], out.detach(), rtol=0, atol=0)  # the no-grad path too
    body.inference = "dense"  # layer by layer (the default is row by row): the same bits
    with torch.no_grad():
        torch.testing.assert_close(body(obs)[0], out.detach(), rtol=0, atol=0)
    with pytest.raises(ValueError, match="model.head_reset must be one of"):
        SpikingBody(head_reset="zero")


@pytest.mark.parametrize("kernel", KERNELS)
def test_backends_agree_and_no_grad_path_is_identical(kernel):
    torch.manual_seed(2)
    body = SpikingBody(head_sizes=(1,), kernel=kernel)
    obs = torch.randn(16, 6) * 2
    fused, c1 = body(obs)
    with torch.no_grad():
        fused_ng, c2 = body(obs)
    body.backend = "snntorch"
    ref, c3 = body(obs)
    torch.testing.assert_close(fused.detach(), fused_ng, rtol=0, atol=0)
    torch.testing.assert_close(fused, ref, rtol=1e-6, atol=1e-6)
    assert torch.equal(c1, c3) and torch.equal(c2, c3)


def test_our_surrogate_is_snntorchs_bit_for_bit_and_keeps_the_dtype():
    """FastSigmoid (picklable, functorch-ready) against snnTorch's own closure, forward and backward."""
    x = torch.randn(1000, requires_grad=True) * 0.3
    x.retain_grad()
    g_out = torch.randn(1000)
    ours, theirs = FastSigmoid(25.0)(x), surrogate.fast_sigmoid(slope=25)(x)
    assert torch.equal(ours, theirs)
    (g1,) = torch.autograd.grad(ours, x, g_out)
    (g2,) = torch.autograd.grad(theirs, x, g_out)
    assert torch.equal(g1, g2)
    assert FastSigmoid(25.0)(x.double()).dtype == torch.float64  # snnTorch's would be float32


def test_eager_calls_take_the_ctx_first_twin_with_the_same_bits():
    """TransformableFunction: eager calls skip torch's per-call argument binding (a ctx-first twin), transforms and
    torch.compile take the setup_context form; both give the same forward and gradient."""
    from uav_snn_rl.models.lif import _FastSigmoidSpike

    x = (torch.randn(64) * 0.2).requires_grad_()
    eager, direct = _FastSigmoidSpike.call(x, 25.0), _FastSigmoidSpike.apply(x, 25.0)
    assert type(eager.grad_fn).__name__.startswith("_FastSigmoidSpikeEager")
    assert not type(direct.grad_fn).__name__.startswith("_FastSigmoidSpikeEager")
    assert torch.equal(eager, direct)
    (g_direct,) = torch.autograd.grad(direct.sum(), x)
    assert torch.equal(torch.autograd.grad(eager.sum(), x)[0], g_direct)
    assert torch.equal(torch.func.grad(lambda t: _FastSigmoidSpike.call(t, 25.0).sum())(x.detach()), g_direct)


def test_compilable_surrogate_matches_snntorch_gradient():
    x = torch.linspace(-2, 2, 101, requires_grad=True)
    ours = StraightThroughFastSigmoid(25.0)(x)
    theirs = surrogate.fast_sigmoid(slope=25)(x)
    assert torch.equal(ours.detach(), theirs.detach())
    (g1,) = torch.autograd.grad(ours.sum(), x)
    (g2,) = torch.autograd.grad(theirs.sum(), x)
    torch.testing.assert_close(g1, g2, rtol=1e-5, atol=1e-7)
    assert math.isclose(float(g2[50]), 1.0, rel_tol=1e-4)  # 1 / (25*|x| + 1)^2 at x ~ 0


def test_membrane_is_not_global_state():
    torch.manual_seed(3)
    body = SpikingBody(head_sizes=(3, 3))
    obs = torch.randn(4, 6)
    first, _ = body(obs)
    body(torch.randn(7, 6) * 10)  # another batch in between must not leak into the next call
    snn.SpikingNeuron.init()  # snnTorch's global reset must not matter either
    again, _ = body(obs)
    assert torch.equal(first, again)


def test_paper_initialisation():
    torch.manual_seed(0)
    body = SpikingBody(head_sizes=(3, 3))
    w = body.hidden[0].weight
    assert abs(float(w.detach().std()) - 0.08) < 0.01 and torch.all(body.hidden[1].bias == 0.05)
    assert [lay.out_features for lay in body.hidden] == [256, 64]


def test_actor_outputs_and_log_prob_of_raw_action():
    torch.manual_seed(4)
    actor = make_actor()
    td = TensorDict({"observation": torch.randn(32, 6)}, [32])
    with torch.no_grad():
        actor(td)
    loc, scale, action = td["loc"], td["scale"], td["action"]
    assert loc.abs().max() <= 0.7 and scale.min() >= 0.03 and scale.max() <= 1.0
    expected = torch.distributions.Normal(loc, scale).log_prob(action).sum(-1)
    torch.testing.assert_close(td["action_log_prob"], expected)
    assert td["actor_spikes"].shape == (32, 2)
    # the policy acts in the raw, unbounded space (the env transform squashes)
    assert actor.spec["action"].is_in(torch.full((3,), 1e6))


def test_actor_maps_nan_to_safe_values():
    actor = make_actor()
    head = policy_head(actor)
    with torch.no_grad():
        for p in head.body.parameters():
            p.fill_(float("nan"))
        loc, scale, _ = head(torch.zeros(2, 6))
    assert torch.equal(loc, torch.zeros(2, 3)) and torch.allclose(scale, torch.full((2, 3), 0.1))


def test_unsquashed_mean_option_and_ann_twin():
    cfg = type("Cfg", (), {"name": "snn", "squash_mean": False})()
    head = policy_head(make_actor(cfg))
    assert head.squash_mean is False
    ann = make_actor(type("Cfg", (), {"name": "ann"})())
    td = ann(TensorDict({"observation": torch.randn(5, 6)}, [5]))
    assert "actor_spikes" not in td.keys() and td["action"].shape == (5, 3)


def test_critic_writes_state_value():
    td = make_critic()(TensorDict({"observation": torch.randn(9, 6)}, [9]))
    assert td["state_value"].shape == (9, 1)


def test_spiking_modules_in_another_torchrl_graph():
    """The same builders drive a gymnasium classic-control env through TorchRL's GymEnv."""
    from torchrl.envs import GymEnv

    env = GymEnv("Pendulum-v1")
    env.set_seed(0)
    actor = make_actor(action_dim=1, action_bound=2.0, in_features=3)
    critic = make_critic(in_features=3)
    with torch.no_grad():
        data = env.rollout(12, actor)
        critic(data)
    assert data.shape == (12,) and data["action"].shape == (12, 1)
    assert data["state_value"].shape == (12, 1) and data["actor_spikes"].shape == (12, 2)
