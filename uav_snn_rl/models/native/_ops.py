"""One ``torch.ops.uav_snn_rl`` op per C kernel (the same name), and the autograd.Functions over them.

Every op is defined by its schema, a *spec* (checks the inputs, returns the output shapes; shared by the CPU
kernel and the fake kernel torch.compile traces with) and a *fill* (writes the outputs through one C call).

The gradients are ``torch.autograd.Function`` classes whose forward and backward call the ops: dynamo traces
them into the graph as it would ``torch.library.register_autograd``, adding half its eager cost. Measured on
this host (1 thread, min of 15 interleaved rounds, the former module loaded beside this one): a 50-row
training pass (the paper protocol's update size) costs +150-200 us over the former ctypes-only code this
way and +390-415 us with register_autograd (its Python autograd kernel redispatches, fills defaults and
wraps every call); a paper-protocol episode runs ~20 such passes.

They are written in the ``setup_context`` form (:mod:`uav_snn_rl.models.autograd`), so torch.func transforms
(``grad``, ``vmap``: TorchRL's functional losses, differentiable estimators, critic ensembles) can run them; a
kernel has no batched form, so under ``vmap`` each op and each Function runs once per slice of the vmapped dim
(:func:`_vmap_by_slices`: what torch's fallback would do, without its warning). Eager calls take a
``ctx``-first twin, as before.
"""

from __future__ import annotations

import math

import torch

from uav_snn_rl.models.autograd import TransformableFunction
from uav_snn_rl.models.native import _loader

LIB = torch.library.Library("uav_snn_rl", "DEF")
_OPS = torch.ops.uav_snn_rl


def _matches(shape: torch.Size, want: tuple) -> bool:
    """Whether a shape matches a pattern of sizes, None (any size) and at most one ... (any number of dims)."""
    if ... in want:
        extra = len(shape) - len(want) + 1  # the dims ... stands for
        if extra < 0:
            return False
        i = want.index(...)
        want = (*want[:i], *(None,) * extra, *want[i + 1 :])
    if len(shape) != len(want):
        return False
    for s, w in zip(shape, want):
        if w is not None and s != w:
            return False
    return True


def _require(op: str, name: str, t: torch.Tensor, want: tuple = (...,)) -> None:
    """A clear error, before any pointer reaches C, unless ``t`` is a float32 CPU tensor of this shape."""
    if t.dtype != torch.float32 or not t.is_cpu or not _matches(t.shape, want):
        text = ", ".join("..." if w is ... else "*" if w is None else str(w) for w in want)
        raise ValueError(
            f"uav_snn_rl::{op}: {name} must be a float32 CPU tensor of shape [{text}], "
            f"got {t.dtype} on {t.device.type} of shape {list(t.shape)}"
        )


def _require_steps(op: str, num_steps: int) -> None:
    if num_steps < 1:
        raise ValueError(f"uav_snn_rl::{op}: num_steps must be >= 1, got {num_steps}")


def _call(name: str, *args) -> None:
    """The C function ``name`` with tensors as pointers. The last guard: each pointer argument of its
    signature (_loader.SIGNATURES) is a contiguous float32 CPU tensor or None (NULL), nothing else."""
    lib = _loader.load()
    if lib is None:
        raise RuntimeError(f"uav_snn_rl native kernels unavailable: {_loader.unavailable_reason()}")
    c_args = list(args)
    for i, (a, kind) in enumerate(zip(args, _loader.SIGNATURES[name], strict=True)):
        if kind is _loader.POINTER and a is not None:
            if not (isinstance(a, torch.Tensor) and a.dtype == torch.float32 and a.is_cpu and a.is_contiguous()):
                raise RuntimeError(f"{name}: argument {i} is not a contiguous float32 CPU tensor")
            c_args[i] = a.data_ptr()
    getattr(lib, name)(*c_args)


def _threads(work: int, per_thread: int) -> int:
    """torch's thread count, at most one thread per ``per_thread`` units of work (below that a thread's
    start-up costs more than it saves)."""
    return max(1, min(torch.get_num_threads(), work // per_thread))


def _synapses(weight: torch.Tensor, bias: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A linear layer's weights as the kernels read them: ``w_t [in, out]`` and the bias, contiguous. The
    caller keeps them in names: they must outlive the native call."""
    return weight.t().contiguous(), bias.contiguous()


def _vmap_by_slices(function, info, in_dims, *args):
    """A batching rule for a kernel with no batched form: one call of ``function`` per slice of the vmapped
    dim, the outputs stacked at dim 0 (``vmap``'s rule signature: ``(outputs, out_dims)``)."""
    slices = [
        function(*(a.select(d, i) if d is not None else a for a, d in zip(args, in_dims)))
        for i in range(info.batch_size)
    ]
    if isinstance(slices[0], tuple):
        outs = tuple(torch.stack(parts) for parts in zip(*slices))
        return outs, (0,) * len(outs)
    return torch.stack(slices), 0


class _KernelFunction(TransformableFunction):
    """An autograd.Function over the kernels (called as ``Cls.call(...)``): under ``vmap`` it runs once per slice
    (:func:`_vmap_by_slices`)."""

    @classmethod
    def vmap(cls, info, in_dims, *args):
        return _vmap_by_slices(cls.call, info, in_dims, *args)


def _define(schema: str, spec, fill) -> None:
    """Define an op: the CPU kernel allocates the outputs spec gives and fills them; the fake kernel makes
    the same checks and shapes without running anything."""
    name = schema.split("(", 1)[0]
    LIB.define(schema)

    def kernel(*args):
        outs = [torch.empty(s, dtype=torch.float32) for s in spec(*args)]
        fill(*args, *outs)
        return outs[0] if len(outs) == 1 else tuple(outs)

    def fake(*args):
        outs = [args[0].new_empty(s, dtype=torch.float32) for s in spec(*args)]
        return outs[0] if len(outs) == 1 else tuple(outs)

    LIB.impl(name, kernel, "CPU")
    torch.library.register_fake(f"uav_snn_rl::{name}", fake, lib=LIB)
    op = getattr(_OPS, name).default
    torch.library.register_vmap(
        f"uav_snn_rl::{name}", lambda info, dims, *args: _vmap_by_slices(op, info, dims, *args), lib=LIB
    )


# --- hidden layers


def _lif_shapes(current, num_steps, beta, threshold, constant, keep_membrane) -> list:
    """Spikes and membranes [T, *shape] (membranes [0] unless kept), counts [*shape]."""
    _require_steps("lif_forward", num_steps)
    _require("lif_forward", "current", current, (...,) if constant else (num_steps, ...))
    shape = list(current.shape if constant else current.shape[1:])
    return [[num_steps, *shape], [num_steps, *shape] if keep_membrane else [0], shape]


def _lif_fill(current, num_steps, beta, threshold, constant, keep_membrane, spikes, mem, counts) -> None:
    _call(
        "lif_forward",
        current.contiguous(),
        int(constant),
        num_steps,
        counts.numel(),
        beta,
        threshold,
        spikes,
        mem if keep_membrane else None,
        counts,
        _threads(spikes.numel(), 65536),
    )


_define(
    "lif_forward(Tensor current, int num_steps, float beta, float threshold, bool constant, "
    "bool keep_membrane) -> (Tensor, Tensor, Tensor)",
    _lif_shapes,
    _lif_fill,
)


def _lif_backward_shapes(grad_spikes, mem, beta, threshold, slope, constant) -> list:
    _require("lif_backward", "mem", mem, (None, ...))
    _require_steps("lif_backward", mem.shape[0])
    _require("lif_backward", "grad_spikes", grad_spikes, tuple(mem.shape))
    return [list(mem.shape[1:] if constant else mem.shape)]


def _lif_backward_fill(grad_spikes, mem, beta, threshold, slope, constant, grad_current) -> None:
    T = mem.shape[0]
    _call(
        "lif_backward",
        grad_spikes.contiguous(),
        mem.contiguous(),
        int(constant),
        T,
        mem.numel() // T,
        beta,
        threshold,
        slope,
        grad_current,
        _threads(mem.numel(), 65536),
    )


_define(
    "lif_backward(Tensor grad_spikes, Tensor mem, float beta, float threshold, float slope, bool constant) -> Tensor",
    _lif_backward_shapes,
    _lif_backward_fill,
)


class LIFLayer(_KernelFunction):
    """A hidden LIF layer over T steps with the fast-sigmoid surrogate; returns (spikes, counts, membranes):
    the membranes are the backward's (an output, as setup_context wants an intermediate it saves)."""

    @staticmethod
    def forward(current, num_steps, beta, threshold, slope, constant):
        spikes, mem, counts = _OPS.lif_forward.default(current, num_steps, beta, threshold, constant, True)
        return spikes, counts, mem

    @staticmethod
    def setup_context(ctx, inputs, output):
        _, _, beta, threshold, slope, constant = inputs
        _, counts, mem = output
        ctx.save_for_backward(mem)
        ctx.consts = (beta, threshold, slope, constant)
        ctx.mark_non_differentiable(counts, mem)

    @staticmethod
    def backward(ctx, grad_spikes, _grad_counts, _grad_mem):
        (mem,) = ctx.saved_tensors
        beta, threshold, slope, constant = ctx.consts
        if grad_spikes is None:  # only the counts were used downstream
            grad_spikes = torch.zeros_like(mem)
        grad = _OPS.lif_backward.default(grad_spikes, mem, beta, threshold, slope, constant)
        return grad, None, None, None, None, None


# --- output heads, read out as their final membrane (reset=False: leaky integrators)


def _final_shapes(current, beta, threshold, reset) -> list:
    _require("lif_final_forward", "current", current, (None, ...))
    _require_steps("lif_final_forward", current.shape[0])
    return [list(current.shape[1:])]


def _final_fill(current, beta, threshold, reset, out) -> None:
    _call("lif_final_forward", current.contiguous(), current.shape[0], out.numel(), beta, threshold, int(reset), out)


_define(
    "lif_final_forward(Tensor current, float beta, float threshold, bool reset) -> Tensor", _final_shapes, _final_fill
)


def _final_backward_shapes(grad_mem, num_steps, beta) -> list:
    _require_steps("lif_final_backward", num_steps)
    _require("lif_final_backward", "grad_mem", grad_mem)
    return [[num_steps, *grad_mem.shape]]


_define(
    "lif_final_backward(Tensor grad_mem, int num_steps, float beta) -> Tensor",
    _final_backward_shapes,
    lambda g, T, beta, out: _call("lif_final_backward", g.contiguous(), T, g.numel(), beta, out),
)


class LIFFinal(_KernelFunction):
    """An output-head LIF layer read out as its final membrane (``reset=False``: a leaky integrator)."""

    @staticmethod
    def forward(current, beta, threshold, reset):
        return _OPS.lif_final_forward.default(current, beta, threshold, reset)

    @staticmethod
    def setup_context(ctx, inputs, output):
        current, beta, _, _ = inputs
        ctx.consts = (current.shape[0], beta)

    @staticmethod
    def backward(ctx, grad_mem):
        # the same with or without reset: the reset carries no gradient
        num_steps, beta = ctx.consts
        return _OPS.lif_final_backward.default(grad_mem, num_steps, beta), None, None, None


# --- synapses fed by spikes, and the row-by-row inference of a whole body


def _spike_linear_shapes(spikes, weight, bias) -> list:
    _require("spike_linear", "spikes", spikes, (..., None))
    _require("spike_linear", "weight", weight, (None, spikes.shape[-1]))
    _require("spike_linear", "bias", bias, (weight.shape[0],))
    return [[*spikes.shape[:-1], weight.shape[0]]]


def _spike_linear_fill(spikes, weight, bias, out) -> None:
    spikes, (w_t, bias) = spikes.contiguous(), _synapses(weight, bias)
    M, K, N = math.prod(spikes.shape[:-1]), spikes.shape[-1], weight.shape[0]
    _call("spike_linear", spikes, M, K, w_t, bias, N, out, _threads(M, 256))


_define("spike_linear(Tensor spikes, Tensor weight, Tensor bias) -> Tensor", _spike_linear_shapes, _spike_linear_fill)


class SpikeLinear(_KernelFunction):
    """The spike_linear op with the gradient of a linear layer (the backward is dense: torch's matmuls)."""

    @staticmethod
    def forward(spikes, weight, bias):
        return _OPS.spike_linear.default(spikes, weight, bias)

    @staticmethod
    def setup_context(ctx, inputs, output):
        spikes, weight, _ = inputs
        ctx.save_for_backward(spikes, weight)

    @staticmethod
    def backward(ctx, grad_out):
        spikes, weight = ctx.saved_tensors
        g = grad_out.reshape(-1, grad_out.shape[-1])
        grad_spikes = (grad_out @ weight) if ctx.needs_input_grad[0] else None
        grad_weight = g.t() @ spikes.reshape(-1, spikes.shape[-1]) if ctx.needs_input_grad[1] else None
        grad_bias = g.sum(0) if ctx.needs_input_grad[2] else None
        return grad_spikes, grad_weight, grad_bias


def _require_body(op: str, current1, w2, b2, w_head, num_steps) -> None:
    """The checks of a two-hidden-layer body's inputs: layer-1 current [B, N1], w2 [N2, N1], b2 [N2], heads [H, N2]."""
    _require_steps(op, num_steps)
    _require(op, "current1", current1, (None, None))
    _require(op, "w2", w2, (None, current1.shape[1]))
    _require(op, "b2", b2, (w2.shape[0],))
    _require(op, "w_head", w_head, (None, w2.shape[0]))


def _event_shapes(current1, w2, b2, w_head, b_head, num_steps, beta, threshold, head_reset) -> list:
    _require_body("snn_event_forward", current1, w2, b2, w_head, num_steps)
    _require("snn_event_forward", "b_head", b_head, (w_head.shape[0],))
    return [[current1.shape[0], w_head.shape[0]], [current1.shape[0], 2]]


def _event_fill(current1, w2, b2, w_head, b_head, num_steps, beta, threshold, head_reset, out, counts) -> None:
    (B, N1), N2, H = current1.shape, w2.shape[0], w_head.shape[0]
    (w2t, b2), (wht, b_head) = _synapses(w2, b2), _synapses(w_head, b_head)
    _call(
        "snn_event_forward",
        current1.contiguous(),
        B,
        N1,
        N2,
        H,
        num_steps,
        w2t,
        b2,
        wht,
        b_head,
        beta,
        threshold,
        int(head_reset),
        out,
        counts,
        _threads(B, 64),
    )


_define(
    "snn_event_forward(Tensor current1, Tensor w2, Tensor b2, Tensor w_head, Tensor b_head, int num_steps, "
    "float beta, float threshold, bool head_reset) -> (Tensor, Tensor)",
    _event_shapes,
    _event_fill,
)


# --- training's first hidden layer and the synapses it feeds, fused: its [T, B, N1] spikes and membranes are
# never stored, the backward recomputes them from the constant input current. Kept because it is measured
# faster: a fast-preset actor update step (minibatch 4096, T=20, 6-256-64) takes 1.37-1.46x longer layer by
# layer at 1 thread and 1.43-1.57x at 2 (medians and minima of 9 interleaved repeats, AMD EPYC with
# AVX-512, shared host; tools/bench_train_body.py, retired: git show 37bcb59:tools/bench_train_body.py).


def _fused_shapes(current, weight, bias, num_steps, beta, threshold) -> list:
    _require_steps("lif_spike_linear_forward", num_steps)
    _require("lif_spike_linear_forward", "current", current, (None, None))
    _require("lif_spike_linear_forward", "weight", weight, (None, current.shape[1]))
    _require("lif_spike_linear_forward", "bias", bias, (weight.shape[0],))
    return [[num_steps, current.shape[0], weight.shape[0]], [current.shape[0]]]


def _fused_fill(current, weight, bias, num_steps, beta, threshold, out, counts) -> None:
    (B, N1), (w_t, b) = current.shape, _synapses(weight, bias)
    _call(
        "lif_spike_linear_forward",
        current.contiguous(),
        B,
        N1,
        num_steps,
        beta,
        threshold,
        w_t,
        b,
        weight.shape[0],
        out,
        counts,
        _threads(B, 8),
    )


_define(
    "lif_spike_linear_forward(Tensor current, Tensor weight, Tensor bias, int num_steps, float beta, "
    "float threshold) -> (Tensor, Tensor)",
    _fused_shapes,
    _fused_fill,
)


def _fused_backward_shapes(current, grad_out, weight, beta, threshold, slope) -> list:
    op = "lif_spike_linear_backward"
    _require(op, "current", current, (None, None))
    _require(op, "grad_out", grad_out, (None, current.shape[0], None))
    _require_steps(op, grad_out.shape[0])
    _require(op, "weight", weight, (grad_out.shape[2], current.shape[1]))
    return [list(current.shape), [current.shape[1], grad_out.shape[2]]]


def _fused_backward_fill(current, grad_out, weight, beta, threshold, slope, grad_current, grad_w_t) -> None:
    # the C splits the weight gradient's rows into blocks fixed by B and uses at most one thread per block
    (B, N1), (T, _, N2) = current.shape, grad_out.shape
    _call(
        "lif_spike_linear_backward",
        current.contiguous(),
        grad_out.contiguous(),
        weight.contiguous(),
        B,
        N1,
        N2,
        T,
        beta,
        threshold,
        slope,
        grad_current,
        grad_w_t,
        torch.get_num_threads(),
    )


_define(
    "lif_spike_linear_backward(Tensor current, Tensor grad_out, Tensor weight, float beta, "
    "float threshold, float slope) -> (Tensor, Tensor)",
    _fused_backward_shapes,
    _fused_backward_fill,
)


class LIFSpikeLinear(_KernelFunction):
    """Layer 1 (constant input current [B, N1]) and its synapses: (layer-2 currents [T, B, N2], counts [B])."""

    @staticmethod
    def forward(current, weight, bias, num_steps, beta, threshold, slope):
        return _OPS.lif_spike_linear_forward.default(current, weight, bias, num_steps, beta, threshold)

    @staticmethod
    def setup_context(ctx, inputs, output):
        current, weight, _, _, beta, threshold, slope = inputs
        ctx.save_for_backward(current, weight)
        ctx.consts = (beta, threshold, slope)
        ctx.mark_non_differentiable(output[1])

    @staticmethod
    def backward(ctx, grad_out, _grad_counts):
        current, weight = ctx.saved_tensors
        # the gradient reaching layer 1's spikes (grad_out @ weight) is formed row by row inside the kernel,
        # never as a [T, B, N1] tensor: writing and reading it back cost more than its arithmetic
        grad_current, grad_w_t = _OPS.lif_spike_linear_backward.default(
            current, grad_out.contiguous(), weight.detach(), *ctx.consts
        )
        return grad_current, grad_w_t.t(), grad_out.sum((0, 1)), None, None, None, None


# --- training's whole two-hidden-layer body, row by row: the forward is snn_event_forward (the same bits as
# layer by layer); the backward recomputes each row's forward in cache and runs the gradient back through the
# heads, layer 2, w2 and layer 1 of that row, so no [T, B, N] spike train, membrane or gradient is ever
# written to memory (python tools/bench.py: snn_train_roofline_fraction).


def _train_backward_shapes(current1, grad_out, w2, b2, w_head, num_steps, beta, threshold, slope) -> list:
    _require_body("snn_train_backward", current1, w2, b2, w_head, num_steps)
    _require("snn_train_backward", "grad_out", grad_out, (current1.shape[0], w_head.shape[0]))
    (N2, N1), H = w2.shape, w_head.shape[0]
    return [list(current1.shape), [N1, N2], [N2], [N2, H], [H]]


def _train_backward_fill(current1, grad_out, w2, b2, w_head, num_steps, beta, threshold, slope, *outs) -> None:
    (B, N1), (N2, H) = current1.shape, (w2.shape[0], w_head.shape[0])
    w2, w2t = w2.contiguous(), w2.t().contiguous()
    _call(
        "snn_train_backward",
        current1.contiguous(),
        grad_out.contiguous(),
        B,
        N1,
        N2,
        H,
        num_steps,
        w2,
        w2t,
        b2.contiguous(),
        w_head.contiguous(),
        beta,
        threshold,
        slope,
        *outs,
        torch.get_num_threads(),
    )


_define(
    "snn_train_backward(Tensor current1, Tensor grad_out, Tensor w2, Tensor b2, Tensor w_head, int num_steps, "
    "float beta, float threshold, float slope) -> (Tensor, Tensor, Tensor, Tensor, Tensor)",
    _train_backward_shapes,
    _train_backward_fill,
)


class SNNTrainBody(_KernelFunction):
    """A two-hidden-layer body from its layer-1 current [B, N1]: (head final membranes [B, H], counts [B, 2])."""

    @staticmethod
    def forward(current1, w2, b2, w_head, b_head, num_steps, beta, threshold, slope, head_reset):
        return _OPS.snn_event_forward.default(current1, w2, b2, w_head, b_head, num_steps, beta, threshold, head_reset)

    @staticmethod
    def setup_context(ctx, inputs, output):
        current1, w2, b2, w_head, _, num_steps, beta, threshold, slope, _ = inputs
        ctx.save_for_backward(current1, w2, b2, w_head)
        ctx.consts = (num_steps, beta, threshold, slope)
        ctx.mark_non_differentiable(output[1])

    @staticmethod
    def backward(ctx, grad_out, _grad_counts):
        current1, w2, b2, w_head = ctx.saved_tensors
        g_c1, g_w2t, g_b2, g_wht, g_bh = _OPS.snn_train_backward.default(
            current1, grad_out.contiguous(), w2.detach(), b2.detach(), w_head.detach(), *ctx.consts
        )
        return g_c1, g_w2t.t(), g_b2, g_wht.t(), g_bh, None, None, None, None, None


# --- the same body from a carried state (model.memory=membrane): the initial membranes of both hidden layers and
# the heads are inputs, the final ones outputs (the heads' final membranes are the read-out), and the backward
# also returns the gradients of the initial membranes, taking those of the final ones: back-propagation through
# the carried state across decisions runs through the kernels.


def _require_state(op: str, current1, w2, w_head, mem1, mem2, mem_head) -> None:
    B = current1.shape[0]
    _require(op, "mem1", mem1, (B, current1.shape[1]))
    _require(op, "mem2", mem2, (B, w2.shape[0]))
    _require(op, "mem_head", mem_head, (B, w_head.shape[0]))


def _event_state_shapes(current1, mem1, mem2, mem_head, w2, b2, w_head, b_head, num_steps, beta, threshold, reset):
    _require_body("snn_event_forward_state", current1, w2, b2, w_head, num_steps)
    _require("snn_event_forward_state", "b_head", b_head, (w_head.shape[0],))
    _require_state("snn_event_forward_state", current1, w2, w_head, mem1, mem2, mem_head)
    B = current1.shape[0]
    return [[B, w_head.shape[0]], [B, 2], list(mem1.shape), list(mem2.shape)]


def _event_state_fill(current1, mem1, mem2, mem_head, w2, b2, w_head, b_head, num_steps, beta, threshold, reset, *outs):
    (B, N1), N2, H = current1.shape, w2.shape[0], w_head.shape[0]
    (w2t, b2), (wht, b_head) = _synapses(w2, b2), _synapses(w_head, b_head)
    states = (mem1.contiguous(), mem2.contiguous(), mem_head.contiguous())
    _call(
        "snn_event_forward_state",
        current1.contiguous(),
        *states,
        B,
        N1,
        N2,
        H,
        num_steps,
        w2t,
        b2,
        wht,
        b_head,
        beta,
        threshold,
        int(reset),
        *outs,
        _threads(B, 64),
    )


_define(
    "snn_event_forward_state(Tensor current1, Tensor mem1, Tensor mem2, Tensor mem_head, Tensor w2, Tensor b2, "
    "Tensor w_head, Tensor b_head, int num_steps, float beta, float threshold, bool head_reset) "
    "-> (Tensor, Tensor, Tensor, Tensor)",
    _event_state_shapes,
    _event_state_fill,
)


def _train_state_shapes(current1, mem1, mem2, grad_out, grad_mem1, grad_mem2, w2, b2, w_head, T, beta, thr, slope):
    op = "snn_train_backward_state"
    _require_body(op, current1, w2, b2, w_head, T)
    _require(op, "grad_out", grad_out, (current1.shape[0], w_head.shape[0]))
    _require_state(op, current1, w2, w_head, mem1, mem2, grad_out)
    _require(op, "grad_mem1", grad_mem1, tuple(mem1.shape))
    _require(op, "grad_mem2", grad_mem2, tuple(mem2.shape))
    (N2, N1), H = w2.shape, w_head.shape[0]
    grads = [list(current1.shape), [N1, N2], [N2], [N2, H], [H]]
    return [*grads, list(mem1.shape), list(mem2.shape), list(grad_out.shape)]


def _train_state_fill(current1, mem1, mem2, grad_out, grad_mem1, grad_mem2, w2, b2, w_head, T, beta, thr, slope, *outs):
    (B, N1), (N2, H) = current1.shape, (w2.shape[0], w_head.shape[0])
    w2, w2t = w2.contiguous(), w2.t().contiguous()
    inputs = [t.contiguous() for t in (current1, mem1, mem2, grad_out, grad_mem1, grad_mem2)]
    _call(
        "snn_train_backward_state",
        *inputs,
        B,
        N1,
        N2,
        H,
        T,
        w2,
        w2t,
        b2.contiguous(),
        w_head.contiguous(),
        beta,
        thr,
        slope,
        *outs,
        torch.get_num_threads(),
    )


_define(
    "snn_train_backward_state(Tensor current1, Tensor mem1, Tensor mem2, Tensor grad_out, Tensor grad_mem1, "
    "Tensor grad_mem2, Tensor w2, Tensor b2, Tensor w_head, int num_steps, float beta, float threshold, "
    "float slope) -> (Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor)",
    _train_state_shapes,
    _train_state_fill,
)


class SNNBodyWithState(_KernelFunction):
    """:class:`SNNTrainBody` from carried membranes: ``(current1, mem1, mem2, mem_head, weights...)`` ->
    ``(head final membranes, counts, final mem1, final mem2)``, differentiable in the membranes too."""

    @staticmethod
    def forward(current1, mem1, mem2, mem_head, w2, b2, w_head, b_head, num_steps, beta, threshold, slope, reset):
        return _OPS.snn_event_forward_state.default(
            current1, mem1, mem2, mem_head, w2, b2, w_head, b_head, num_steps, beta, threshold, reset
        )

    @staticmethod
    def setup_context(ctx, inputs, output):
        current1, mem1, mem2, _, w2, b2, w_head, _, num_steps, beta, threshold, slope, _ = inputs
        ctx.save_for_backward(current1, mem1, mem2, w2, b2, w_head)
        ctx.consts = (num_steps, beta, threshold, slope)
        ctx.mark_non_differentiable(output[1])

    @staticmethod
    def backward(ctx, grad_out, _grad_counts, grad_mem1, grad_mem2):
        current1, mem1, mem2, w2, b2, w_head = ctx.saved_tensors
        # an output the loss did not use has no gradient: zeros (the kernel adds them)
        grad_out = torch.zeros(current1.shape[0], w_head.shape[0]) if grad_out is None else grad_out
        grad_mem1 = torch.zeros_like(mem1) if grad_mem1 is None else grad_mem1
        grad_mem2 = torch.zeros_like(mem2) if grad_mem2 is None else grad_mem2
        g_c1, g_w2t, g_b2, g_wht, g_bh, g_m1, g_m2, g_mh = _OPS.snn_train_backward_state.default(
            current1,
            mem1.detach(),
            mem2.detach(),
            grad_out.contiguous(),
            grad_mem1.contiguous(),
            grad_mem2.contiguous(),
            w2.detach(),
            b2.detach(),
            w_head.detach(),
            *ctx.consts,
        )
        return g_c1, g_m1, g_m2, g_mh, g_w2t.t(), g_b2, g_wht.t(), g_bh, None, None, None, None, None


# --- model.memory=recurrent and adaptive without gradient: the body from its carried state with recurrent synapses
# (v1, v2 [N, N], nn.Linear layout, fed by the previous internal step's spikes) and/or adaptive thresholds (adapt1,
# adapt2 the carried adaptations); None: not this variant. The forward gives the torch loop's bits; the backward
# (snn_memory_backward, SNNMemoryBody below) recomputes each row in cache, as snn_train_backward does.


def _memory_shapes(current1, mem1, mem2, mem_head, adapt1, adapt2, v1, v2, w2, b2, w_head, b_head, T, *consts):
    op = "snn_memory_forward"
    _require_body(op, current1, w2, b2, w_head, T)
    _require(op, "b_head", b_head, (w_head.shape[0],))
    _require_state(op, current1, w2, w_head, mem1, mem2, mem_head)
    (B, N1), N2 = current1.shape, w2.shape[0]
    for name, t, want in (
        ("adapt1", adapt1, (B, N1)),
        ("adapt2", adapt2, (B, N2)),
        ("v1", v1, (N1, N1)),
        ("v2", v2, (N2, N2)),
    ):
        if t is not None:
            _require(op, name, t, want)
    if (adapt1 is None) != (adapt2 is None) or (v1 is None) != (v2 is None):
        raise ValueError(f"uav_snn_rl::{op}: adapt1 and adapt2 (and v1 and v2) are given together or not at all")
    adapted = [[B, N1], [B, N2]] if adapt1 is not None else [[0], [0]]
    return [[B, w_head.shape[0]], [B, 2], [B, N1], [B, N2], *adapted]


def _memory_fill(current1, mem1, mem2, mem_head, adapt1, adapt2, v1, v2, w2, b2, w_head, b_head, T, *rest):
    beta, threshold, decay, strength, head_reset, *outs = rest
    (B, N1), N2, H = current1.shape, w2.shape[0], w_head.shape[0]
    (w2t, b2), (wht, b_head) = _synapses(w2, b2), _synapses(w_head, b_head)
    recurrent = [None if v is None else v.t().contiguous() for v in (v1, v2)]
    states = [None if t is None else t.contiguous() for t in (mem1, mem2, mem_head, adapt1, adapt2)]
    adapted = outs[4:] if adapt1 is not None else [None, None]
    om = 1.0 - decay  # rounded to float32 as the torch loop's (1 - decay) * s rounds it
    _call(
        "snn_memory_forward",
        current1.contiguous(),
        *states,
        *recurrent,
        B,
        N1,
        N2,
        H,
        T,
        w2t,
        b2,
        wht,
        b_head,
        beta,
        threshold,
        decay,
        om,
        strength,
        int(head_reset),
        *outs[:4],
        *adapted,
        _threads(B, 16),
    )


_define(
    "snn_memory_forward(Tensor current1, Tensor mem1, Tensor mem2, Tensor mem_head, Tensor? adapt1, Tensor? adapt2, "
    "Tensor? v1, Tensor? v2, Tensor w2, Tensor b2, Tensor w_head, Tensor b_head, int num_steps, float beta, "
    "float threshold, float decay, float strength, bool head_reset) "
    "-> (Tensor, Tensor, Tensor, Tensor, Tensor, Tensor)",
    _memory_shapes,
    _memory_fill,
)


def _memory_backward_shapes(current1, mem1, mem2, adapt1, adapt2, v1, v2, grad_out, grad_mem1, grad_mem2, *rest):
    grad_adapt1, grad_adapt2, w2, b2, w_head, T = rest[:6]
    op = "snn_memory_backward"
    _require_body(op, current1, w2, b2, w_head, T)
    _require_state(op, current1, w2, w_head, mem1, mem2, grad_out)
    (B, N1), N2, H = current1.shape, w2.shape[0], w_head.shape[0]
    for name, t, want in (("grad_mem1", grad_mem1, (B, N1)), ("grad_mem2", grad_mem2, (B, N2))):
        _require(op, name, t, want)
    optional = (("adapt1", adapt1, (B, N1)), ("adapt2", adapt2, (B, N2)), ("grad_adapt1", grad_adapt1, (B, N1)))
    for name, t, want in (*optional, ("grad_adapt2", grad_adapt2, (B, N2)), ("v1", v1, (N1, N1)), ("v2", v2, (N2, N2))):
        if t is not None:
            _require(op, name, t, want)
    if len({adapt1 is None, adapt2 is None, grad_adapt1 is None, grad_adapt2 is None}) > 1 or (v1 is None) != (
        v2 is None
    ):
        raise ValueError(f"uav_snn_rl::{op}: the adaptations (and their gradients), and v1 and v2, go together")
    rec = [[N1, N1], [N2, N2]] if v1 is not None else [[0], [0]]
    adapted = [[B, N1], [B, N2]] if adapt1 is not None else [[0], [0]]
    return [[B, N1], [N1, N2], [N2], [N2, H], [H], *rec, [B, N1], [B, N2], [B, H], *adapted]


def _memory_backward_fill(current1, mem1, mem2, adapt1, adapt2, v1, v2, grad_out, grad_mem1, grad_mem2, *rest):
    grad_adapt1, grad_adapt2, w2, b2, w_head, T, beta, threshold, decay, strength, slope, *outs = rest
    (B, N1), N2, H = current1.shape, w2.shape[0], w_head.shape[0]
    contiguous = [None if t is None else t.contiguous() for t in (current1, mem1, mem2, adapt1, adapt2)]
    recurrent = [None if v is None else f(v) for v in (v1,) for f in (torch.Tensor.contiguous, _transposed)]
    recurrent += [None if v is None else f(v) for v in (v2,) for f in (torch.Tensor.contiguous, _transposed)]
    grads = [None if t is None else t.contiguous() for t in (grad_out, grad_mem1, grad_mem2, grad_adapt1, grad_adapt2)]
    outs = list(outs)
    if v1 is None:
        outs[5] = outs[6] = None
    if adapt1 is None:
        outs[10] = outs[11] = None
    _call(
        "snn_memory_backward",
        *contiguous,
        *recurrent,
        *grads,
        B,
        N1,
        N2,
        H,
        T,
        w2.contiguous(),
        w2.t().contiguous(),
        b2.contiguous(),
        w_head.contiguous(),
        beta,
        threshold,
        decay,
        1.0 - decay,
        strength,
        slope,
        *outs,
        torch.get_num_threads(),
    )


def _transposed(v: torch.Tensor) -> torch.Tensor:
    return v.t().contiguous()


_define(
    "snn_memory_backward(Tensor current1, Tensor mem1, Tensor mem2, Tensor? adapt1, Tensor? adapt2, Tensor? v1, "
    "Tensor? v2, Tensor grad_out, Tensor grad_mem1, Tensor grad_mem2, Tensor? grad_adapt1, Tensor? grad_adapt2, "
    "Tensor w2, Tensor b2, Tensor w_head, int num_steps, float beta, float threshold, float decay, float strength, "
    "float slope) -> (Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor)",
    _memory_backward_shapes,
    _memory_backward_fill,
)


class SNNMemoryBody(_KernelFunction):
    """snn_memory_forward with its gradient (recurrent and adaptive memory in training): ``(current1, mem1, mem2,
    mem_head, adapt1, adapt2, v1, v2, w2, b2, w_head, b_head, ...)`` -> the forward's six outputs; the backward
    recomputes each row in cache (snn_memory_backward) and returns the gradients of the current, the initial
    state, the recurrent weights and the other weights."""

    @staticmethod
    def forward(c1, m1, m2, mh, a1, a2, v1, v2, w2, b2, wh, bh, T, beta, threshold, decay, strength, slope, reset):
        return _OPS.snn_memory_forward.default(
            c1, m1, m2, mh, a1, a2, v1, v2, w2, b2, wh, bh, T, beta, threshold, decay, strength, reset
        )

    @staticmethod
    def setup_context(ctx, inputs, output):
        c1, m1, m2, _, a1, a2, v1, v2, w2, b2, wh, _, T, beta, threshold, decay, strength, slope, _ = inputs
        ctx.save_for_backward(c1, m1, m2, a1, a2, v1, v2, w2, b2, wh)
        ctx.consts = (T, beta, threshold, decay, strength, slope)
        ctx.mark_non_differentiable(output[1])

    @staticmethod
    def backward(ctx, g_out, _g_counts, g_m1, g_m2, g_a1, g_a2):
        c1, m1, m2, a1, a2, v1, v2, w2, b2, wh = ctx.saved_tensors
        zeros = lambda g, like: torch.zeros_like(like) if g is None else g  # noqa: E731  (an unused output)
        g_out = torch.zeros(c1.shape[0], wh.shape[0]) if g_out is None else g_out
        g_m1, g_m2 = zeros(g_m1, m1), zeros(g_m2, m2)
        adaptive = a1 is not None
        g_a1, g_a2 = (zeros(g_a1, a1), zeros(g_a2, a2)) if adaptive else (None, None)
        detached = [None if t is None else t.detach() for t in (m1, m2, a1, a2, v1, v2)]
        grads = _OPS.snn_memory_backward.default(
            c1, *detached, g_out, g_m1, g_m2, g_a1, g_a2, w2.detach(), b2.detach(), wh.detach(), *ctx.consts
        )
        g_c1, g_w2t, g_b2, g_wht, g_bh, g_v1t, g_v2t, g_m10, g_m20, g_mh0, g_a10, g_a20 = grads
        rec = (g_v1t.t(), g_v2t.t()) if v1 is not None else (None, None)
        adapt = (g_a10, g_a20) if adaptive else (None, None)
        consts = (None,) * 7
        return (g_c1, g_m10, g_m20, g_mh0, *adapt, *rec, g_w2t.t(), g_b2, g_wht.t(), g_bh, *consts)
