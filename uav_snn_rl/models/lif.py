"""Leaky integrate-and-fire dynamics, identical to ``snntorch.Leaky`` (subtract reset, reset_delay=True).

snnTorch's update for one step, with membrane ``U`` and input current ``I``::

    reset_t = H(U_{t-1} - thr)                  # detached, from the membrane *before* the update
    U_t     = clamp(beta, 0, 1) * U_{t-1} + I_t - reset_t * thr
    S_t     = H(U_t - thr)                      # surrogate gradient: fast sigmoid

The functions here run a whole layer over all T steps at once (the layer-by-layer schedule: layer l's spikes
for every step are known before layer l+1 starts, because nothing feeds back). That turns T small matmuls
per layer into one, and computes the first layer's constant input current once. Since ``reset_t`` is the
forward value of ``S_{t-1}``, it is taken from the previous spike instead of being recomputed. Without
gradient (collection, evaluation) the surrogate is skipped entirely. The membrane state is a local
variable -- never snnTorch's process-global hidden state.
"""

from __future__ import annotations

import torch

from uav_snn_rl.models.autograd import TransformableFunction


class _FastSigmoidSpike(TransformableFunction):
    """snnTorch's ``FastSigmoid`` with the same arithmetic (forward ``x > 0``, backward
    ``grad / (slope*|x| + 1)^2``), written in the ``setup_context`` form (:mod:`uav_snn_rl.models.autograd`) so
    that it runs under torch.func transforms (``grad``, ``vmap``, TorchRL's functional losses and ensembles);
    its vmap rule is generated from its own torch ops. The spikes keep the input's dtype (snnTorch's are always
    float32)."""

    generate_vmap_rule = True

    @staticmethod
    def forward(x: torch.Tensor, slope: float) -> torch.Tensor:
        return (x > 0).to(x.dtype)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        x, slope = inputs
        ctx.save_for_backward(x)
        ctx.slope = slope

    @staticmethod
    def backward(ctx, grad_output):
        (x,) = ctx.saved_tensors
        return grad_output.clone() / (ctx.slope * torch.abs(x) + 1.0) ** 2, None


class FastSigmoid:
    """The spike function with the fast-sigmoid surrogate gradient, as a picklable callable (snnTorch's
    ``surrogate.fast_sigmoid`` returns a closure, which ``pickle`` and TorchRL's multiprocess collectors
    cannot send). The same bits as snnTorch's in forward and backward (tests/test_models.py)."""

    def __init__(self, slope: float = 25.0):
        self.slope = float(slope)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return _FastSigmoidSpike.call(x, self.slope)

    def __repr__(self) -> str:
        return f"FastSigmoid(slope={self.slope})"


class StraightThroughFastSigmoid(FastSigmoid):
    """The same surrogate as a straight-through expression, for ``torch.compile`` (an ``autograd.Function``
    keeping ``slope`` on ``ctx`` is rejected by dynamic-shape compilation).

    Forward: ``x > 0`` exactly. Backward: the gradient of ``x / (1 + slope*|x|)``, i.e.
    ``1 / (slope*|x| + 1)^2`` up to float rounding (a test checks it against snnTorch's).
    """

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        soft = x / (1.0 + self.slope * x.abs())
        return (x > 0).to(x.dtype) + (soft - soft.detach())


def _membrane_step(
    mem: torch.Tensor, cur: torch.Tensor, reset: torch.Tensor | None, beta: float, threshold: float
) -> torch.Tensor:
    # the same operations in the same order as snnTorch: (beta * U + I) - reset * thr
    mem = beta * mem + cur
    if reset is not None:
        mem = mem - (reset if threshold == 1.0 else reset * threshold)
    return mem


def lif_over_time(
    current: torch.Tensor,
    num_steps: int,
    beta: float,
    threshold: float,
    spike_fn,
    constant_input: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Run one LIF layer for ``num_steps`` steps from a zero membrane.

    Args:
        current: ``[T, ..., N]`` input current per step, or ``[..., N]`` when ``constant_input`` (the same
            current every step, as the first layer sees).
    Returns:
        ``(spikes [T, ..., N], final membrane [..., N])``.
    """
    beta = min(max(float(beta), 0.0), 1.0)
    grad = torch.is_grad_enabled() and current.requires_grad
    mem = torch.zeros_like(current if constant_input else current[0])
    reset = None  # U_0 = 0 is below threshold: no reset on the first step
    spikes = []
    for t in range(num_steps):
        mem = _membrane_step(mem, current if constant_input else current[t], reset, beta, threshold)
        if grad:
            spk = spike_fn(mem - threshold)
            reset = spk.detach()
        else:
            spk = (mem - threshold > 0).to(mem.dtype)
            reset = spk
        spikes.append(spk)
    return torch.stack(spikes, dim=0), mem


def lif_final_membrane(current: torch.Tensor, beta: float, threshold: float, reset: bool = True) -> torch.Tensor:
    """Output-head LIF: only its final membrane is read, so its spikes are never formed.

    With ``reset`` (the paper's heads) the reset still acts (it is part of the membrane's dynamics) and carries
    no gradient, as in snnTorch. Without it the head is a leaky integrator (snnTorch's
    ``reset_mechanism="none"``): ``U_t = beta*U_{t-1} + I_t``, a membrane that is linear in its input and not
    held near the threshold.
    """
    beta = min(max(float(beta), 0.0), 1.0)
    mem = torch.zeros_like(current[0])
    spiked = None
    for cur in current.unbind(0):  # one backward node for all steps (indexing makes one zero-filled grad each)
        mem = _membrane_step(mem, cur, spiked, beta, threshold)
        if reset:
            spiked = (mem.detach() - threshold > 0).to(mem.dtype)
    return mem
