"""The native LIF kernels (``lif_kernels.c``, built and loaded by :mod:`._loader`) as ``torch.ops.uav_snn_rl`` ops.

Why: an eager 20-step LIF layer is ~80 small torch ops, and on a CPU each costs microseconds of dispatch
-- far more than its arithmetic. The C loops do a whole layer's T steps in one call with exactly
snnTorch's float32 arithmetic (tests check bit-equality of spikes and membranes). A layer fed by spikes
adds only the weight rows of the inputs that spiked (:func:`spike_linear`), in one fixed order, so the
layer-by-layer path and the row-by-row inference kernel give the same bits; the other matmuls (the first
layer, the backward's) stay in torch.

Each C kernel is a ``torch.library`` op of the same name (:mod:`._ops`): the dispatcher checks its schema's
argument types, a fake kernel gives ``torch.compile`` the output shapes (one graph node, no graph break),
and before any pointer reaches C the op checks dtype (float32), device (CPU) and every shape (a wrong one
raises ``ValueError``) and makes its inputs contiguous. The differentiable functions below are
``torch.autograd.Function`` classes over those ops, which dynamo traces into the graph (:mod:`._ops` says
why not ``register_autograd``). The ops are defined with ``torch.library.Library`` rather than the
``custom_op`` decorator, which always adds an autograd layer: measured on this host, a trivial op's
no-grad call costs 4.6 us defined this way, 18.7 us through ``custom_op`` (1.4 us as a plain function);
the paper protocol makes ~190 native calls per episode (48 of them batch-1 decisions).
"""

from __future__ import annotations

import torch

from uav_snn_rl.models.native import _ops  # defines the torch.ops.uav_snn_rl ops
from uav_snn_rl.models.native._loader import SIGNATURES, available, cache_dir, unavailable_reason

__all__ = [
    "SIGNATURES",
    "available",
    "cache_dir",
    "lif_backward",
    "lif_final_backward",
    "lif_final_forward",
    "lif_forward",
    "lif_layer",
    "lif_spike_linear",
    "snn_body_with_state",
    "snn_event_forward",
    "snn_memory_forward",
    "snn_train_body",
    "spike_linear",
    "supports",
    "unavailable_reason",
]

_OPS = torch.ops.uav_snn_rl


def supports(t: torch.Tensor) -> bool:
    """The kernels take float32 CPU tensors (others use the torch path)."""
    return t.dtype == torch.float32 and t.device.type == "cpu" and available()


def lif_forward(
    current: torch.Tensor, num_steps: int, beta: float, threshold: float, constant: bool, keep_membrane: bool
):
    """A hidden layer without gradient: spikes ``[T, *shape]``, membranes ``[T, *shape]`` (or None) and
    per-value counts ``[*shape]``; ``current`` is ``[*shape]`` when ``constant``, else ``[T, *shape]``."""
    spikes, mem, counts = _OPS.lif_forward.default(current, num_steps, beta, threshold, constant, keep_membrane)
    return spikes, (mem if keep_membrane else None), counts


def lif_layer(
    current: torch.Tensor, num_steps: int, beta: float, threshold: float, slope: float, constant: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """A hidden LIF layer over T steps with the fast-sigmoid surrogate gradient: (spikes, counts)."""
    spikes, counts, _ = _ops.LIFLayer.call(current, num_steps, beta, threshold, slope, constant)
    return spikes, counts


def lif_backward(
    grad_spikes: torch.Tensor, mem: torch.Tensor, beta: float, threshold: float, slope: float, constant: bool
) -> torch.Tensor:
    return _OPS.lif_backward.default(grad_spikes, mem, beta, threshold, slope, constant)


def lif_final_forward(current: torch.Tensor, beta: float, threshold: float, reset: bool = True) -> torch.Tensor:
    """Final membrane ``[*shape]`` of output heads fed ``[T, *shape]`` that fire and reset, or (``reset=False``)
    of leaky integrators; differentiable."""
    return _ops.LIFFinal.call(current, beta, threshold, reset)


def lif_final_backward(grad_mem: torch.Tensor, num_steps: int, beta: float) -> torch.Tensor:
    return _OPS.lif_final_backward.default(grad_mem, num_steps, beta)


def spike_linear(spikes: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``F.linear(spikes, weight, bias)`` for 0/1 inputs (any nonzero counts as a spike), summing only the
    weight rows of the inputs that spiked (bias first, then ascending input order: the same sum as
    :func:`snn_event_forward`); differentiable (the backward is dense: torch's matmuls)."""
    return _ops.SpikeLinear.call(spikes, weight, bias)


def snn_event_forward(
    current1: torch.Tensor,
    w2: torch.Tensor,
    b2: torch.Tensor,
    w_head: torch.Tensor,
    b_head: torch.Tensor,
    num_steps: int,
    beta: float,
    threshold: float,
    head_reset: bool = True,
):
    """Row-by-row inference of a two-hidden-layer spiking body from its layer-1 current ``[B, N1]``:
    ``(head final membranes [B, H], hidden spike counts [B, 2])``, bit-equal to the layer-by-layer kernels.
    Weights in ``nn.Linear`` layout; ``head_reset=False``: leaky-integrator heads. No gradient."""
    return _OPS.snn_event_forward.default(current1, w2, b2, w_head, b_head, num_steps, beta, threshold, head_reset)


def lif_spike_linear(
    current: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor,
    num_steps: int,
    beta: float,
    threshold: float,
    slope: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The first hidden layer (constant input current ``[B, N1]``) and the synapses it feeds, fused:
    ``(layer-2 currents [T, B, N2], spikes per row [B])``, the same bits as :func:`lif_layer` then
    :func:`spike_linear`. Layer 1's spikes and membranes ([T, B, N1] each) are never stored: the backward
    recomputes them from the current, row by row."""
    return _ops.LIFSpikeLinear.call(current, weight, bias, num_steps, beta, threshold, slope)


def snn_train_body(
    current1: torch.Tensor,
    w2: torch.Tensor,
    b2: torch.Tensor,
    w_head: torch.Tensor,
    b_head: torch.Tensor,
    num_steps: int,
    beta: float,
    threshold: float,
    slope: float,
    head_reset: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Training's two-hidden-layer spiking body from its layer-1 current ``[B, N1]``, row by row:
    ``(head final membranes [B, H], hidden spike counts [B, 2])``, the same bits as :func:`snn_event_forward`
    (and the layer-by-layer kernels), differentiable with the fast-sigmoid surrogate. The backward recomputes
    each row's forward in cache, so no ``[T, B, N]`` tensor is stored (the gradients agree with the layer-by-layer
    path to float rounding)."""
    return _ops.SNNTrainBody.call(current1, w2, b2, w_head, b_head, num_steps, beta, threshold, slope, head_reset)


def snn_body_with_state(
    current1: torch.Tensor,
    mem1: torch.Tensor,
    mem2: torch.Tensor,
    mem_head: torch.Tensor,
    w2: torch.Tensor,
    b2: torch.Tensor,
    w_head: torch.Tensor,
    b_head: torch.Tensor,
    num_steps: int,
    beta: float,
    threshold: float,
    slope: float,
    head_reset: bool = True,
):
    """A two-hidden-layer spiking body from carried membranes (``model.memory=membrane``), row by row:
    ``(head final membranes [B, H], counts [B, 2], final mem1 [B, N1], final mem2 [B, N2])`` from the layer-1
    current ``[B, N1]`` and the initial membranes ``mem1``, ``mem2``, ``mem_head``. From zero membranes it gives
    :func:`snn_event_forward`'s bits. Without gradient the inference kernel alone; with it differentiable in
    the current, the membranes and the weights (the backward recomputes each row in cache, as
    :func:`snn_train_body`'s)."""
    args = (current1, mem1, mem2, mem_head, w2, b2, w_head, b_head, num_steps, beta, threshold)
    if torch.is_grad_enabled():
        return _ops.SNNBodyWithState.call(*args, slope, head_reset)
    return _OPS.snn_event_forward_state.default(*args, head_reset)


def snn_memory_forward(
    current1: torch.Tensor,
    mems: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    adapts: tuple[torch.Tensor, torch.Tensor] | None,
    recurrent: tuple[torch.Tensor, torch.Tensor] | None,
    w2: torch.Tensor,
    b2: torch.Tensor,
    w_head: torch.Tensor,
    b_head: torch.Tensor,
    num_steps: int,
    beta: float,
    threshold: float,
    decay: float = 0.0,
    strength: float = 0.0,
    head_reset: bool = True,
    slope: float = 25.0,
):
    """The row-by-row two-hidden-layer body from its carried state with recurrent synapses
    (``recurrent``: ``(V1, V2)``, fed by the previous internal step's spikes) and/or adaptive thresholds
    (``adapts``: the carried adaptations of both layers; ``decay``, ``strength``): ``(head final membranes,
    counts [B, 2], final mem1, final mem2, final adapt1, final adapt2)`` (the last two empty without adaptation).
    ``mems``: the initial membranes of both hidden layers and the heads. With gradient enabled it is
    differentiable in the current, the state, the recurrent weights and the other weights (``slope``: the
    surrogate's): the backward recomputes each row in cache (``snn_memory_backward``)."""
    adapt1, adapt2 = adapts if adapts is not None else (None, None)
    v1, v2 = recurrent if recurrent is not None else (None, None)
    args = (
        current1,
        *mems,
        adapt1,
        adapt2,
        v1,
        v2,
        w2,
        b2,
        w_head,
        b_head,
        num_steps,
        beta,
        threshold,
        decay,
        strength,
    )
    if torch.is_grad_enabled():
        return _ops.SNNMemoryBody.call(*args, slope, head_reset)
    return _OPS.snn_memory_forward.default(*args, head_reset)
