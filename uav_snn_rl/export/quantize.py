"""Post-training quantisation as neuromorphic chips need it: int8 weights, 16-bit fixed-point states.

Weights: per layer (per NIR ``Affine``/``Linear`` node, or per ``nn.Linear``; the two output heads are one layer),
symmetric int8: ``scale = max|W| / 127``, ``W_q = clamp(round(W / scale), -127, 127) * scale``. The stored values
are the dequantised floats, so every NIR runtime runs them unchanged; ``int_weights`` gives the integers and scale.

States: the membranes, the threshold, the leak ``beta`` and the biases in a signed 16-bit fixed-point format
``Q(16 - 1 - f).f`` (``f`` fractional bits, saturating; :class:`FixedPoint`). :class:`FixedPointBody` runs our
neuron (:mod:`uav_snn_rl.models.lif`'s update) with every state rounded to that format after each operation, as an
integer datapath would: ``v_t = q(q(beta_q * v_{t-1}) + I_t - thr_q * s_{t-1})`` with ``I_t`` the int8-weight
current rounded to the format. With ``bits=None`` it is the float32 actor exactly (a test checks it). Norse and
Rockpool run float32 states (neither has a fixed-point neuron): in them only the weights are int8.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from uav_snn_rl.envs.refusals import require

QUANT_MODES = ("none", "int8")
INT8_MAX = 127
STATE_BITS = 16  # the fixed-point word of membranes, threshold, leak and biases
STATE_FRAC_BITS = 10  # Q5.10: range [-32, 32), resolution 2^-10 (the trained policies' membranes stay within +-32)


def check_quantize(mode: str) -> None:
    require(mode in QUANT_MODES, "quantize", mode, f"one of {', '.join(QUANT_MODES)}")


def int_weights(w) -> tuple[np.ndarray, float]:
    """(int8 weights, scale) of one layer, symmetric per layer: ``w ~ q * scale``."""
    w = np.asarray(w, dtype=np.float64)
    peak = float(np.abs(w).max())
    scale = peak / INT8_MAX if peak > 0 else 1.0
    return np.clip(np.rint(w / scale), -INT8_MAX, INT8_MAX).astype(np.int8), scale


def quantize_weight(w):
    """The int8-quantised (dequantised) weights of one layer, same type and dtype as ``w`` (numpy or torch)."""
    if isinstance(w, torch.Tensor):
        return torch.from_numpy(quantize_weight(w.detach().cpu().numpy())).to(w.dtype)
    q, scale = int_weights(w)
    return (q.astype(np.float64) * scale).astype(np.asarray(w).dtype)


def quantize_graph(graph):
    """A copy of a NIR graph with every Affine/Linear weight int8 per node (subgraphs included)."""
    import nir

    graph = copy.deepcopy(graph)
    for node in _nodes(graph):
        if isinstance(node, (nir.Affine, nir.Linear)):
            node.weight = quantize_weight(np.asarray(node.weight, dtype=np.float32))
    return graph


def _nodes(graph):
    import nir

    for node in graph.nodes.values():
        yield node
        if isinstance(node, nir.NIRGraph):
            yield from _nodes(node)


@dataclass(frozen=True)
class FixedPoint:
    """Signed ``bits``-bit fixed point with ``frac`` fractional bits; ``q(x)`` rounds to nearest and saturates."""

    bits: int = STATE_BITS
    frac: int = STATE_FRAC_BITS

    @property
    def step(self) -> float:
        return 2.0**-self.frac

    @property
    def limits(self) -> tuple[float, float]:
        top = 2 ** (self.bits - 1)
        return -top * self.step, (top - 1) * self.step

    def q(self, x: torch.Tensor) -> torch.Tensor:
        lo, hi = self.limits
        return (torch.round(x / self.step) * self.step).clamp(lo, hi)


class FixedPointBody(torch.nn.Module):
    """Our spiking body (``SpikingBody``'s weights and neuron) with int8 weights and fixed-point states.

    ``forward(obs) -> (head membranes, spike counts [.., L], hidden spike trains [T, .., N])`` like
    ``SpikingBody(obs, return_trains=True)``. ``fmt=None``: float32 states (the weights alone quantised, or
    nothing with ``int8=False``).
    """

    def __init__(self, body, int8: bool = True, fmt: FixedPoint | None = FixedPoint()):
        super().__init__()
        self.num_steps, self.head_reset, self.fmt = body.num_steps, body.head_reset, fmt
        layers = [(lyr.weight, lyr.bias) for lyr in body.hidden]
        layers.append(body._head_weights())
        q = self._q
        self.layers = [((quantize_weight(w) if int8 else w).detach(), q(b.detach())) for w, b in layers]
        self.beta = q(torch.tensor(min(max(body.beta, 0.0), 1.0)))
        self.threshold = q(torch.tensor(body.threshold))

    def _q(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.fmt is None else self.fmt.q(x)

    @torch.no_grad()
    def forward(self, obs: torch.Tensor):
        q = self._q
        current = q(torch.nn.functional.linear(obs, *self.layers[0]))  # constant over the T steps
        current = current.expand(self.num_steps, *current.shape)
        trains, counts = [], []
        for w, b in self.layers[1:]:
            spikes, _ = self._lif(current, fire=True)
            trains.append(spikes)
            counts.append(spikes.sum(dim=(0, -1)))
            current = q(torch.nn.functional.linear(spikes, w, b))
        _, mem = self._lif(current, fire=self.head_reset == "subtract")
        return mem, torch.stack(counts, dim=-1), trains

    def _lif(self, current: torch.Tensor, fire: bool):
        """Our neuron over ``current [T, ..., N]`` from zero: (spikes [T, ..., N], final pre-reset membrane)."""
        q, beta, thr = self._q, self.beta, self.threshold
        mem = torch.zeros_like(current[0])
        spk, out = None, []
        for cur in current.unbind(0):
            mem = q(q(beta * mem) + cur) if self.fmt is not None else beta * mem + cur
            if spk is not None and fire:
                mem = q(mem - spk * thr) if self.fmt is not None else mem - (spk if float(thr) == 1.0 else spk * thr)
            spk = (mem - thr > 0).to(mem.dtype)
            out.append(spk)
        return torch.stack(out), mem
