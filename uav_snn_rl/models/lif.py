"""Leaky integrate-and-fire dynamics, identical to ``snntorch.Leaky`` (subtract reset, reset_delay=True).

snnTorch's update for one step, with membrane ``U`` and input current ``I``::

    reset_t = H(U_{t-1} - thr)                  # detached, from the membrane *before* the update
    U_t     = clamp(beta, 0, 1) * U_{t-1} + I_t - reset_t * thr
    S_t     = H(U_t - thr)                      # surrogate gradient: fast sigmoid

The functions here run a whole layer over all T steps at once (the layer-by-layer schedule: layer l's spikes
for every step are known before layer l+1 starts, because nothing feeds back). That turns T small matmuls
per layer into one, and computes the first layer's constant input current once. The membrane state is a
local variable -- never snnTorch's process-global hidden state.
"""

from __future__ import annotations

import torch
from snntorch import surrogate


def make_spike_fn(slope: float = 25.0):
    """snnTorch's own fast-sigmoid surrogate (forward: Heaviside of ``U - thr`` > 0)."""
    return surrogate.fast_sigmoid(slope=slope)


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
    first = current if constant_input else current[0]
    mem = torch.zeros_like(first)
    spikes = []
    for t in range(num_steps):
        cur = current if constant_input else current[t]
        reset = (mem - threshold > 0).to(mem.dtype)  # == H(U_{t-1} - thr), no gradient (as snnTorch's detach)
        mem = beta * mem + cur - reset * threshold
        spikes.append(spike_fn(mem - threshold))
    return torch.stack(spikes, dim=0), mem


def lif_final_membrane(current: torch.Tensor, beta: float, threshold: float) -> torch.Tensor:
    """Output-head LIF: only its final membrane is read, so its spikes are never formed.

    The reset still acts (it is part of the membrane's dynamics) and carries no gradient, as in snnTorch.
    """
    beta = min(max(float(beta), 0.0), 1.0)
    mem = torch.zeros_like(current[0])
    for t in range(current.shape[0]):
        reset = (mem - threshold > 0).to(mem.dtype)
        mem = beta * mem + current[t] - reset * threshold
    return mem
