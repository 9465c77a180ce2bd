"""The native LIF kernels against the torch LIF loop: bit-equal forward, equal gradients, safe fallback."""

import ast
import os
import subprocess
import sys

import pytest
import torch

from uav_snn_rl.models import native
from uav_snn_rl.models.lif import FastSigmoid, lif_final_membrane, lif_over_time
from uav_snn_rl.models.native import _loader, _ops
from uav_snn_rl.models.spiking import SpikingBody

pytestmark = pytest.mark.skipif(not native.available(), reason=f"native kernels: {native.unavailable_reason()}")


@pytest.mark.parametrize("constant", [True, False])
def test_hidden_layer_forward_is_bit_equal_and_gradient_matches(constant):
    torch.manual_seed(0)
    shape = (7, 33) if constant else (12, 7, 33)
    cur = (torch.randn(shape) * 1.5 + 0.6).requires_grad_()
    ref_spk, _ = lif_over_time(cur, 12, 0.9, 1.0, FastSigmoid(25.0), constant_input=constant)
    spk, cnt = native.lif_layer(cur, 12, 0.9, 1.0, 25.0, constant)
    assert 0 < ref_spk.mean() < 1, "the input must make some neurons spike and some not"
    assert torch.equal(spk, ref_spk)
    assert torch.equal(cnt, ref_spk.sum(0))
    w = torch.randn_like(spk)
    (g_ref,) = torch.autograd.grad((ref_spk * w).sum(), cur)
    (g,) = torch.autograd.grad((spk * w).sum(), cur)
    assert g_ref.abs().max() > 0
    torch.testing.assert_close(g, g_ref, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("constant", [True, False])
def test_hidden_layer_kernels_are_bit_equal_on_any_thread_count(constant):
    """The kernels split values over threads in chunks: 1 or 2 threads, a last chunk that is not full, the same
    bits (each value's arithmetic does not depend on the split)."""
    torch.manual_seed(3)
    n = 3 * 65536 + 77  # above the one-thread cut-off, not a multiple of the chunk (4096)
    cur = torch.randn(n if constant else (4, n)) * 1.5 + 0.6
    grad = torch.randn(4, n)
    results = []
    before = torch.get_num_threads()
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            spk, mem, cnt = native.lif_forward(cur, 4, 0.9, 1.0, constant, keep_membrane=True)
            results.append((spk, mem, cnt, native.lif_backward(grad, mem, 0.9, 1.0, 25.0, constant)))
    finally:
        torch.set_num_threads(before)
    ref_spk, ref_mem = lif_over_time(cur, 4, 0.9, 1.0, FastSigmoid(25.0), constant_input=constant)
    assert torch.equal(results[0][0], ref_spk) and torch.equal(results[0][1][-1], ref_mem)
    for a, b in zip(*results):
        assert torch.equal(a, b)


@pytest.mark.parametrize("reset", [True, False])
def test_output_head_final_membrane_is_bit_equal_and_gradient_matches(reset):
    torch.manual_seed(1)
    cur = (torch.randn(20, 5, 6) + 0.8).requires_grad_()
    ref = lif_final_membrane(cur, 0.9, 1.0, reset=reset)
    out = native.lif_final_forward(cur, 0.9, 1.0, reset)
    assert torch.equal(out, ref)
    with torch.no_grad():
        assert torch.equal(native.lif_final_forward(cur, 0.9, 1.0, reset), ref)
    # the input makes the heads cross the threshold, so the flag matters
    assert (lif_final_membrane(cur, 0.9, 1.0, reset=not reset) - ref).abs().max() > 1.0
    (g_ref,) = torch.autograd.grad(ref.sum(), cur)
    (g,) = torch.autograd.grad(out.sum(), cur)
    torch.testing.assert_close(g, g_ref, rtol=1e-6, atol=1e-7)


def test_non_float32_input_uses_the_torch_path():
    torch.manual_seed(2)
    body = SpikingBody(head_sizes=(3, 3), kernel="native").double()
    with torch.no_grad():  # snnTorch's surrogate itself returns float32 spikes, so float64 is inference-only
        out, counts = body(torch.randn(4, 6, dtype=torch.float64))
    assert out.dtype == torch.float64 and counts.shape == (4, 2)


def test_disabled_native_kernels_fall_back_to_torch(tmp_path):
    code = (
        "from uav_snn_rl.models import native; from uav_snn_rl.models.spiking import SpikingBody; import torch;"
        "assert not native.available(); b = SpikingBody(head_sizes=(1,)); print(b(torch.zeros(2, 6))[0].shape)"
    )
    env = {**os.environ, "UAV_SNN_RL_NATIVE": "0", "UAV_SNN_RL_CACHE": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    assert "torch.Size([2, 1])" in out.stdout
    strict_code = "from uav_snn_rl.models.spiking import SpikingBody; SpikingBody(kernel='native')"
    strict = subprocess.run(
        [sys.executable, "-c", strict_code], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert strict.returncode != 0 and "native LIF kernels are unavailable" in strict.stderr


def test_spike_linear_is_a_linear_layer_on_any_thread_count():
    """Only the weight rows of the inputs that spiked are summed: F.linear's values to float rounding and
    its gradients, the same bits on 1 or 2 threads."""
    torch.manual_seed(4)
    spikes = (torch.rand(5, 301, 64) < 0.2).float()
    spikes[0, 0] = 0.0  # a row without any spike is the bias
    w, b = (torch.randn(7, 64) * 0.3).requires_grad_(), torch.randn(7).requires_grad_()
    before = torch.get_num_threads()
    try:
        outs = []
        for threads in (1, 2):
            torch.set_num_threads(threads)
            outs.append(native.spike_linear(spikes, w, b))
    finally:
        torch.set_num_threads(before)
    assert torch.equal(outs[0], outs[1])
    ref = torch.nn.functional.linear(spikes, w, b)
    torch.testing.assert_close(outs[0], ref, rtol=1e-6, atol=1e-6)
    assert torch.equal(outs[0][0, 0], b.detach())
    spk = spikes.clone().requires_grad_()
    g_out = torch.randn_like(ref)
    g_ref = torch.autograd.grad(torch.nn.functional.linear(spk, w, b), (spk, w, b), g_out)
    g = torch.autograd.grad(native.spike_linear(spk, w, b), (spk, w, b), g_out)
    for a, r in zip(g, g_ref):
        torch.testing.assert_close(a, r, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("head_reset", ["subtract", "none"])
def test_event_driven_inference_is_bit_equal_to_the_layer_by_layer_forward(head_reset):
    """Row by row (event) or layer by layer, without or with gradient: the same neurons and the same synaptic
    sums, so the same bits; and the values agree with snnTorch's loop."""
    torch.manual_seed(3)
    event = SpikingBody(head_sizes=(3, 3), inference="event", head_reset=head_reset)
    dense = SpikingBody(head_sizes=(3, 3), inference="dense", head_reset=head_reset)
    loop = SpikingBody(head_sizes=(3, 3), head_reset=head_reset, backend="snntorch")
    dense.load_state_dict(event.state_dict())
    loop.load_state_dict(event.state_dict())
    obs = torch.randn(300, 6) * 2
    with torch.no_grad():
        out_e, cnt_e = event(obs)
        out_d, cnt_d = dense(obs)
        ref, ref_cnt = loop(obs)
    assert cnt_d.sum() > 0
    assert torch.equal(out_e, out_d) and torch.equal(cnt_e, cnt_d)
    torch.testing.assert_close(out_e, ref, rtol=1e-5, atol=1e-5)
    assert torch.equal(cnt_e, ref_cnt)
    out_g, cnt_g = event(obs)  # with gradient (training) the layer-by-layer path runs
    assert out_g.requires_grad and torch.equal(out_g.detach(), out_d) and torch.equal(cnt_g, cnt_d)


def test_event_inference_is_a_config_choice():
    with pytest.raises(ValueError, match="runtime.inference"):
        SpikingBody(inference="sparse")


@pytest.mark.parametrize("B", [30, 200, 4096])
def test_fused_first_layer_is_bit_equal_forward_and_its_gradients_match_on_any_thread_count(B):
    """Training's fused layer 1 + synapses (spikes and membranes recomputed in the backward): the same
    layer-2 currents and counts as lif_layer then spike_linear, bit for bit; the input gradient (its g_c2 @ w2
    formed row by row in the kernel, not by torch's matmul), weight and bias gradients to float rounding; and
    the same bits on 1 or 2 threads (the weight gradient's rows in 1, 7 or 16 blocks)."""
    torch.manual_seed(5)
    N1, N2, T = 48, 10, 12
    cur = (torch.randn(B, N1) * 1.5 + 0.6).requires_grad_()
    w, b = (torch.randn(N2, N1) * 0.3).requires_grad_(), (torch.randn(N2) * 0.1).requires_grad_()
    g_out = torch.randn(T, B, N2)
    spk, cnt = native.lif_layer(cur, T, 0.9, 1.0, 25.0, True)
    ref = native.spike_linear(spk, w, b)
    g_ref = torch.autograd.grad(ref, (cur, w, b), g_out)
    assert 0 < spk.mean() < 1
    before = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            out, counts = native.lif_spike_linear(cur, w, b, T, 0.9, 1.0, 25.0)
            results.append((out, counts, *torch.autograd.grad(out, (cur, w, b), g_out)))
    finally:
        torch.set_num_threads(before)
    out, counts, g_cur, g_w, g_b = results[0]
    assert torch.equal(out, ref) and torch.equal(counts, cnt.sum(-1))
    torch.testing.assert_close(g_cur, g_ref[0], rtol=1e-5, atol=1e-6 * float(g_ref[0].abs().max()))
    # the weight gradient is a sum over T*B terms in another order than the matmul's: both lie within the
    # worst-case bound of float32 summation, (n - 1) * 2^-24 * sum|terms|, of the exact (float64) sum
    s64, g64 = spk.detach().double().reshape(-1, N1), g_out.double().reshape(-1, N2)
    exact, bound = g64.t() @ s64, (T * B - 1) * 2.0**-24 * (g64.abs().t() @ s64)
    for g_w_any in (g_w, g_ref[1]):
        assert ((g_w_any.double() - exact).abs() <= bound).all()
    torch.testing.assert_close(g_b, g_ref[2], rtol=1e-5, atol=1e-5)
    for x, y in zip(*results):
        assert torch.equal(x, y)


@pytest.mark.parametrize("head_reset", [False, True])
@pytest.mark.parametrize(("B", "N1", "N2", "H"), [(1, 48, 10, 6), (45, 37, 13, 1), (300, 64, 24, 6)])
def test_row_by_row_training_body_is_the_layer_by_layer_body(B, N1, N2, H, head_reset):
    """Training's whole body row by row (native.snn_train_body): the outputs and counts of the layer-by-layer
    ops bit for bit; every gradient (input current, w2, b2, head weights and bias) to float rounding; the
    same bits on 1 or 2 threads (weight gradients summed in blocks fixed by B)."""
    torch.manual_seed(B + N1)
    args = [
        torch.randn(B, N1) * 1.5 + 0.3,
        torch.randn(N2, N1) * 0.3,
        torch.randn(N2) * 0.1 + 0.3,
        torch.randn(H, N2) * 0.3,
        torch.randn(H),
    ]
    args = [a.requires_grad_() for a in args]
    ref_out, ref_counts = _training_body(*args, head_reset=head_reset)
    g_out = torch.randn_like(ref_out)
    ref_grads = torch.autograd.grad(ref_out, args, g_out)
    assert 0 < float(ref_counts[:, 1].sum()) < B * N2 * 12  # layer 2 fires, but not always
    before, results = torch.get_num_threads(), []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            out, counts = native.snn_train_body(*args, 12, 0.9, 1.0, 25.0, head_reset)
            results.append((out, counts, *torch.autograd.grad(out, args, g_out)))
    finally:
        torch.set_num_threads(before)
    out, counts, *grads = results[0]
    assert torch.equal(out, ref_out) and torch.equal(counts, ref_counts)
    for g, ref in zip(grads, ref_grads):
        torch.testing.assert_close(g, ref, rtol=1e-5, atol=1e-6 * float(ref.abs().max()))
    for x, y in zip(*results):
        assert torch.equal(x, y)


def test_training_body_rejects_a_gradient_of_another_shape():
    args = [torch.randn(4, 8), torch.randn(3, 8), torch.randn(3), torch.randn(2, 3)]
    with pytest.raises(ValueError, match=r"snn_train_backward: grad_out must be .* of shape \[4, 2\]"):
        torch.ops.uav_snn_rl.snn_train_backward(args[0], torch.randn(4, 3), *args[1:], 5, 0.9, 1.0, 25.0)


def _lif_from(cur, constant, mem, T=12, beta=0.9, thr=1.0):
    """A hidden LIF layer from membrane ``mem``, in plain torch: the first reset is the spike ``mem`` stands for."""
    spike, prev, spikes = FastSigmoid(25.0), None, []
    prev = spike(mem - thr)
    for t in range(T):
        mem = beta * mem + (cur if constant else cur[t]) - prev.detach() * thr
        prev = spike(mem - thr)
        spikes.append(prev)
    return torch.stack(spikes), mem


def _head_from(cur, mem, head_reset, beta=0.9, thr=1.0):
    fired = (mem.detach() - thr > 0).float() if head_reset else torch.zeros_like(mem)
    for c in cur.unbind(0):
        mem = beta * mem + c - fired * thr
        fired = (mem.detach() - thr > 0).float() if head_reset else fired
    return mem


def _stateful_body(cur, m1, m2, mh, w2, b2, wh, bh, head_reset):
    """The two-hidden-layer body from carried membranes, layer by layer: torch loops, event-ordered synapses."""
    s1, u1 = _lif_from(cur, True, m1)
    s2, u2 = _lif_from(native.spike_linear(s1, w2, b2), False, m2)
    out = _head_from(native.spike_linear(s2, wh, bh), mh, head_reset)
    return out, torch.stack([s1.sum((0, -1)), s2.sum((0, -1))], -1), u1, u2


def _body_args(B, N1, N2, H, seed):
    torch.manual_seed(seed)
    cur = torch.randn(B, N1) * 1.5 + 0.3
    weights = [torch.randn(N2, N1) * 0.3, torch.randn(N2) * 0.1 + 0.3, torch.randn(H, N2) * 0.3, torch.randn(H)]
    mems = [torch.randn(B, n) * 0.8 + 0.2 for n in (N1, N2, H)]  # some above the threshold: a first-step reset
    return [cur, *mems, *weights]


@pytest.mark.parametrize("head_reset", [False, True])
@pytest.mark.parametrize(("B", "N1", "N2", "H"), [(1, 48, 10, 6), (45, 37, 13, 1), (300, 64, 24, 6)])
def test_body_with_carried_state_is_the_torch_loop_forward_and_backward(B, N1, N2, H, head_reset):
    """native.snn_body_with_state (model.memory=membrane) from nonzero membranes: outputs, counts and final
    membranes bit for bit against the torch loop; every gradient (current, the three initial membranes, weights),
    with gradients also reaching the final membranes (the next decision's), to float rounding; the same bits on
    1 or 2 threads."""
    args = [a.requires_grad_() for a in _body_args(B, N1, N2, H, B + N1)]
    cur, m1, m2, mh, w2, b2, wh, bh = args
    ref = _stateful_body(*args, head_reset)
    assert bool((m1 > 1).any()) and 0 < float(ref[1][:, 1].detach().sum()) < B * N2 * 12
    g_out, g_u1, g_u2 = (torch.randn_like(t) for t in (ref[0], ref[2], ref[3]))
    ref_grads = torch.autograd.grad([ref[0], ref[2], ref[3]], args, [g_out, g_u1, g_u2])
    before, results = torch.get_num_threads(), []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            out, counts, u1, u2 = native.snn_body_with_state(*args, 12, 0.9, 1.0, 25.0, head_reset)
            grads = torch.autograd.grad([out, u1, u2], args, [g_out, g_u1, g_u2])
            results.append((out, counts, u1, u2, *grads))
    finally:
        torch.set_num_threads(before)
    for x, y in zip(results[0][:4], ref):
        assert torch.equal(x, y)
    for g, r in zip(results[0][4:], ref_grads):
        assert r.abs().max() > 0
        torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-6 * float(r.abs().max()))
    for x, y in zip(*results):
        assert torch.equal(x, y)
    with torch.no_grad():  # the inference kernel: the same bits
        for x, y in zip(native.snn_body_with_state(*args[:8], 12, 0.9, 1.0, 25.0, head_reset), ref):
            assert torch.equal(x, y)


@pytest.mark.parametrize("head_reset", [False, True])
def test_body_with_zero_state_is_the_memoryless_body_bit_for_bit(head_reset):
    """From rest the stateful kernels compute what the memoryless ones do: outputs, counts and every gradient."""
    cur, *_, w2, b2, wh, bh = _body_args(50, 40, 16, 6, 2)
    args = [a.requires_grad_() for a in (cur, w2, b2, wh, bh)]
    zeros = [torch.zeros(50, n) for n in (40, 16, 6)]
    out, counts, _, _ = native.snn_body_with_state(args[0], *zeros, *args[1:], 12, 0.9, 1.0, 25.0, head_reset)
    ref_out, ref_counts = native.snn_train_body(*args, 12, 0.9, 1.0, 25.0, head_reset)
    assert torch.equal(out, ref_out) and torch.equal(counts, ref_counts)
    g = torch.randn_like(out)
    for x, y in zip(torch.autograd.grad(out, args, g), torch.autograd.grad(ref_out, args, g)):
        assert torch.equal(x, y)


def test_body_with_state_rejects_a_state_of_another_shape():
    cur, m1, m2, mh, *weights = _body_args(4, 8, 3, 2, 0)
    with pytest.raises(ValueError, match=r"snn_event_forward_state: mem2 must be .* of shape \[4, 3\]"):
        native.snn_body_with_state(cur, m1, torch.randn(4, 5), mh, *weights, 5, 0.9, 1.0, 25.0)


def _memory_layer_from(ff, constant, mem, adapt, v, T=12, beta=0.9, thr=1.0, decay=0.95, strength=1.5):
    """A hidden layer from its carried state in plain torch autograd, with recurrent synapses ``v`` (summed as the
    kernels sum: 0 + the rows of the spikes, then added) and/or adaptive thresholds (``adapt``)."""
    spike = FastSigmoid(25.0)
    theta = thr if adapt is None else thr + strength * adapt
    s, spikes = spike(mem - theta), []
    for t in range(T):
        cur = ff if constant else ff[t]
        if v is not None:
            cur = cur + native.spike_linear(s, v, torch.zeros(v.shape[0]))
        if adapt is None:
            mem = beta * mem + cur - s.detach() * thr
        else:
            sub = s.detach() * theta.detach()
            adapt = decay * adapt + (1.0 - decay) * s
            theta = thr + strength * adapt
            mem = beta * mem + cur - sub
        s = spike(mem - theta)
        spikes.append(s)
    return torch.stack(spikes), mem, adapt


def _memory_body(cur, m1, m2, mh, adapts, rec, w2, b2, wh, bh, head_reset):
    (a1, a2), (v1, v2) = adapts or (None, None), rec or (None, None)
    s1, u1, a1 = _memory_layer_from(cur, True, m1, a1, v1)
    s2, u2, a2 = _memory_layer_from(native.spike_linear(s1, w2, b2), False, m2, a2, v2)
    out = _head_from(native.spike_linear(s2, wh, bh), mh, head_reset)
    counts = torch.stack([s1.sum((0, -1)), s2.sum((0, -1))], -1)
    return [out, counts, u1, u2, *((a1, a2) if adapts else ())]


@pytest.mark.parametrize("head_reset", [False, True])
@pytest.mark.parametrize("variant", ["recurrent", "adaptive", "both"])
def test_memory_kernels_are_the_torch_loop_from_a_carried_state(variant, head_reset):
    """native.snn_memory_forward (model.memory=recurrent / adaptive) from nonzero membranes and adaptations:
    outputs, counts, final membranes and adaptations bit for bit against the torch loop (with and without
    gradient); every gradient (current, initial membranes and adaptations, recurrent and other weights, with
    gradients reaching the final state too) to float rounding; 1 or 2 threads bit for bit."""
    B, N1, N2, H = 37, 40, 16, 6
    cur, m1, m2, mh, w2, b2, wh, bh = _body_args(B, N1, N2, H, 11)
    adapts = [torch.rand(B, N1), torch.rand(B, N2)] if variant != "recurrent" else []
    rec = [torch.randn(N1, N1) * 0.2, torch.randn(N2, N2) * 0.2] if variant != "adaptive" else []
    leaves = [t.requires_grad_() for t in (cur, m1, m2, mh, *adapts, *rec, w2, b2, wh, bh)]
    adapts, rec = (tuple(adapts) or None), (tuple(rec) or None)
    ref = _memory_body(cur, m1, m2, mh, adapts, rec, w2, b2, wh, bh, head_reset)
    assert 0 < float(ref[1][:, 1].detach().sum()) < B * N2 * 12
    outputs = [ref[0], *ref[2:]]  # everything but the counts carries a gradient
    weights = [torch.randn_like(t) for t in outputs]
    ref_grads = torch.autograd.grad(outputs, leaves, weights)
    before, results = torch.get_num_threads(), []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            out = native.snn_memory_forward(
                cur, (m1, m2, mh), adapts, rec, w2, b2, wh, bh, 12, 0.9, 1.0, 0.95, 1.5, head_reset
            )
            out = list(out if adapts else out[:4])
            grads = torch.autograd.grad([out[0], *out[2:]], leaves, weights)
            results.append([*out, *grads])
    finally:
        torch.set_num_threads(before)
    n = len(ref)
    for x, y in zip(results[0][:n], ref, strict=True):
        assert torch.equal(x, y)
    for g, r in zip(results[0][n:], ref_grads, strict=True):
        assert r.abs().max() > 0
        torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-6 * float(r.abs().max()))
    assert all(torch.equal(x, y) for x, y in zip(*results))
    with torch.no_grad():  # the inference kernel: the same bits
        again = native.snn_memory_forward(
            cur, (m1, m2, mh), adapts, rec, w2, b2, wh, bh, 12, 0.9, 1.0, 0.95, 1.5, head_reset
        )
        assert all(torch.equal(x, y) for x, y in zip(again, ref))
    with pytest.raises(ValueError, match="adapt1 and adapt2"):
        torch.ops.uav_snn_rl.snn_memory_forward(
            cur, m1, m2, mh, m1, None, None, None, w2, b2, wh, bh, 12, 0.9, 1.0, 0.9, 1.0, True
        )


def _training_body(cur, w2, b2, wh, bh, head_reset=False):
    """A two-layer body's training forward through the differentiable ops."""
    c2, n1 = native.lif_spike_linear(cur, w2, b2, 12, 0.9, 1.0, 25.0)
    s2, n2 = native.lif_layer(c2, 12, 0.9, 1.0, 25.0, False)
    out = native.lif_final_forward(native.spike_linear(s2, wh, bh), 0.9, 1.0, head_reset)
    return out, torch.stack([n1, n2.sum(-1)], -1)


def test_ops_compile_in_one_graph_with_the_eager_bits():
    """torch.compile sees the kernels as ops (fullgraph: a graph break would raise): the forward and every
    gradient the kernels compute are eager's bits; the bias gradients are torch sums in the backward formulas,
    which inductor may reorder, so they agree to float rounding."""
    torch.manual_seed(6)
    args = [
        torch.randn(64, 32) * 1.5 + 0.6,
        torch.randn(16, 32) * 0.3,
        torch.randn(16) * 0.1 + 0.3,
        torch.randn(6, 16) * 0.3,
        torch.randn(6),
    ]
    args = [a.requires_grad_() for a in args]
    results = []
    for fn in (_training_body, torch.compile(_training_body, fullgraph=True)):
        out, counts = fn(*args)
        results.append((out, counts, *torch.autograd.grad(out.square().sum(), args)))
    (out, counts, g_cur, g_w2, g_b2, g_wh, g_bh), ref = results
    assert counts.sum() > 0
    for x, y in zip((out, counts, g_cur, g_w2, g_wh), (ref[0], ref[1], ref[2], ref[3], ref[5])):
        assert torch.equal(x, y)
    torch.testing.assert_close(g_b2, ref[4], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(g_bh, ref[6], rtol=1e-5, atol=1e-5)
    row_body = lambda *a: native.snn_train_body(*a, 12, 0.9, 1.0, 25.0, False)  # noqa: E731
    eager, compiled = [], []
    for fn, into in ((row_body, eager), (torch.compile(row_body, fullgraph=True), compiled)):
        out, counts = fn(*args)
        into.extend((out, counts, *torch.autograd.grad(out.square().sum(), args)))
    for x, y in zip(eager, compiled):
        assert torch.equal(x, y)
    event = torch.compile(native.snn_event_forward, fullgraph=True)
    with torch.no_grad():
        for x, y in zip(event(*args, 12, 0.9, 1.0, False), native.snn_event_forward(*args, 12, 0.9, 1.0, False)):
            assert torch.equal(x, y)


def test_ops_reject_wrong_inputs_before_any_pointer_reaches_c():
    spikes, w, b = (torch.rand(4, 8) < 0.3).float(), torch.randn(3, 8), torch.randn(3)
    with pytest.raises(ValueError, match=r"spike_linear: spikes must be a float32 CPU tensor .* got torch.float64"):
        native.spike_linear(spikes.double(), w, b)
    with pytest.raises(ValueError, match=r"weight must be .* of shape \[\*, 8\], got .* \[3, 7\]"):
        native.spike_linear(spikes, torch.randn(3, 7), b)
    with pytest.raises(ValueError, match="bias"):
        native.spike_linear(spikes, w, torch.randn(4))
    with pytest.raises(ValueError, match=r"current must be .* of shape \[5, \.\.\.\]"):  # T steps of current
        native.lif_forward(torch.randn(4, 3), 5, 0.9, 1.0, False, False)
    with pytest.raises(ValueError, match=r"weight must be .* of shape \[3, 8\]"):
        torch.ops.uav_snn_rl.lif_spike_linear_backward(
            torch.randn(4, 8), torch.randn(2, 4, 3), torch.randn(3, 7), 0.9, 1.0, 25.0
        )
    with pytest.raises(ValueError, match="num_steps must be >= 1"):
        native.lif_final_backward(torch.randn(3), 0, 0.9)
    with pytest.raises(RuntimeError, match="Expected a value of type 'int'"):  # the schema checks types
        native.lif_forward(torch.randn(3), 2.0, 0.9, 1.0, True, False)
    with pytest.raises(RuntimeError, match="is not a contiguous float32 CPU tensor"):  # the last guard before C
        _ops._call("lif_final_backward", torch.randn(4, 3).t(), 2, 12, 0.9, torch.empty(2, 3, 4))
    # non-contiguous inputs are made contiguous first: the same bits
    assert torch.equal(
        native.spike_linear(spikes.t().contiguous().t(), w.t().contiguous().t(), b), native.spike_linear(spikes, w, b)
    )


def test_ctypes_signatures_are_checked_against_the_c_source():
    source = _loader.SOURCE.read_text()
    _loader.check_signatures(source, _loader.SIGNATURES)  # as at every load
    short = {**_loader.SIGNATURES, "spike_linear": _loader.SIGNATURES["spike_linear"][:-1]}
    with pytest.raises(RuntimeError, match="spike_linear"):
        _loader.check_signatures(source, short)
    narrowed = source.replace("int64_t M, int64_t K, const float *restrict w_t", "int M, int64_t K, const float *w_t")
    assert narrowed != source
    with pytest.raises(RuntimeError, match="spike_linear"):
        _loader.check_signatures(narrowed, _loader.SIGNATURES)
    with pytest.raises(RuntimeError, match="uav_new"):
        _loader.check_signatures(source + "\nvoid uav_new(float *x, int64_t n) {}\n", _loader.SIGNATURES)


def test_build_drops_an_optional_flag_the_compiler_refuses(tmp_path):
    """A compiler without OpenMP (as Apple's clang): the build probes the optional flags, builds without
    -fopenmp, and the kernels give the same bits (one thread)."""
    cc = tmp_path / "cc-no-openmp"
    cc.write_text(
        '#!/bin/sh\nfor a in "$@"; do [ "$a" = -fopenmp ] && { echo "no -fopenmp" >&2; exit 1; }; done\nexec cc "$@"\n'
    )
    cc.chmod(0o755)
    code = (
        "import torch; from uav_snn_rl.models import native; assert native.available(), "
        "native.unavailable_reason(); torch.manual_seed(0); x = torch.randn(300, 40) + 0.5;"
        "print(native.lif_spike_linear(x, torch.randn(7, 40), torch.randn(7), 20, 0.9, 1.0, 25.0)[0].tolist())"
    )
    env = {**os.environ, "CC": str(cc), "UAV_SNN_RL_CACHE": str(tmp_path / "cache")}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    torch.manual_seed(0)
    x = torch.randn(300, 40) + 0.5
    ref = native.lif_spike_linear(x, torch.randn(7, 40), torch.randn(7), 20, 0.9, 1.0, 25.0)[0]
    assert torch.equal(torch.tensor(ast.literal_eval(out.stdout)), ref)
    assert len(list((tmp_path / "cache").glob("lif_kernels_*.so"))) == 1
