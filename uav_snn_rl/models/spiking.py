"""The paper's spiking actor and critic bodies (section 3.2), and their ANN twins (same shapes, same init).

A body maps a ``[..., 6]`` observation to the final membranes of its output heads. Two backends compute the
spiking body: ``"fused"`` (layer-by-layer, :mod:`uav_snn_rl.models.lif`) and ``"snntorch"`` (the reference
implementation's step-by-step loop of ``snntorch.Leaky`` modules). Tests prove they agree in outputs and
gradients; ``fused`` is the default because it is several times faster.
"""

from __future__ import annotations

from collections.abc import Sequence

import snntorch as snn
import torch
from torch import nn
from torch.nn import functional

from uav_snn_rl.envs.dynamics import TaskParams
from uav_snn_rl.models import native
from uav_snn_rl.models.config import BACKENDS, DEFAULTS, HEAD_RESETS, INFERENCE_MODES, KERNELS
from uav_snn_rl.models.lif import FastSigmoid, StraightThroughFastSigmoid, lif_final_membrane, lif_over_time


def init_linear(layer: nn.Linear, std: float, bias: float) -> nn.Linear:
    nn.init.normal_(layer.weight, mean=0.0, std=std)
    nn.init.constant_(layer.bias, bias)
    return layer


class SpikingBody(nn.Module):
    """Linear+LIF hidden layers, then Linear+LIF output heads read out as their final membrane.

    The observation is fed as the same input current at each of the ``num_steps`` internal steps.
    ``forward`` returns ``(head membranes [..., sum(head sizes)], spike counts per hidden layer [..., L])``,
    the counts summed over neurons and steps; ``forward(obs, return_trains=True)`` adds the hidden layers'
    spike trains (a list of ``[T, ..., N_l]``), for spike statistics.
    ``kernel`` and ``inference`` choose how it computes (the runtime config group), never what.
    """

    def __init__(
        self,
        in_features: int = 6,
        hidden: Sequence[int] = tuple(DEFAULTS.hidden),
        head_sizes: Sequence[int] = (3, 3),
        num_steps: int = DEFAULTS.num_steps,
        beta: float = DEFAULTS.beta,
        threshold: float = DEFAULTS.threshold,
        surrogate_slope: float = DEFAULTS.surrogate_slope,
        init_std: float = DEFAULTS.init_std,
        init_bias: float = DEFAULTS.init_bias,
        backend: str = DEFAULTS.backend,
        kernel: str = KERNELS[0],
        inference: str = INFERENCE_MODES[0],
        head_reset: str = DEFAULTS.head_reset,
    ):
        super().__init__()
        if head_reset not in HEAD_RESETS:
            raise ValueError(f"model.head_reset must be one of {HEAD_RESETS}, got {head_reset!r}")
        # the paper's output neurons fire and reset like the hidden ones, which holds their final membrane
        # (the read-out) near the threshold; "none" makes them leaky integrators (they never fire)
        self.head_reset = head_reset
        if backend not in BACKENDS:
            raise ValueError(f"model.backend must be one of {BACKENDS}, got {backend!r}")
        if kernel not in KERNELS:
            raise ValueError(f"runtime.kernel must be one of {KERNELS}, got {kernel!r}")
        if kernel == "native" and not native.available():
            raise RuntimeError(
                f"runtime.kernel=native but the native LIF kernels are unavailable: {native.unavailable_reason()}"
            )
        self.kernel = kernel
        if inference not in INFERENCE_MODES:
            raise ValueError(f"runtime.inference must be one of {INFERENCE_MODES}, got {inference!r}")
        self.inference = inference
        if num_steps < 1:
            raise ValueError(f"model.num_steps must be >= 1, got {num_steps!r}")
        if not 0 < beta <= 1:
            raise ValueError(f"model.beta must lie in (0, 1], got {beta!r}")
        self.num_steps, self.beta, self.threshold, self.backend = int(num_steps), float(beta), float(threshold), backend
        self.head_sizes = tuple(int(h) for h in head_sizes)
        sizes = [in_features, *hidden]
        self.hidden = nn.ModuleList(init_linear(nn.Linear(a, b), init_std, init_bias) for a, b in zip(sizes, sizes[1:]))
        self.heads = nn.ModuleList(init_linear(nn.Linear(sizes[-1], h), init_std, init_bias) for h in self.head_sizes)
        self.surrogate_slope = float(surrogate_slope)
        self.spike_fn = FastSigmoid(surrogate_slope)  # snnTorch's surrogate, picklable and functorch-ready

    @property
    def num_hidden_neurons(self) -> tuple[int, ...]:
        return tuple(layer.out_features for layer in self.hidden)

    def use_compilable_surrogate(self) -> None:
        """Prepare the fused backend for ``torch.compile`` of the pure-torch loop: the torch LIF loop with the
        straight-through surrogate (snnTorch's surrogate does not compile). The native kernels need none of this:
        they are ``torch.library`` ops that compile as they are (tests/test_native_kernels.py)."""
        self.spike_fn = StraightThroughFastSigmoid(self.surrogate_slope)
        self.kernel = "torch"

    def forward(self, obs: torch.Tensor, return_trains: bool = False):
        if self.backend == "snntorch":
            out = self._forward_snntorch(obs, return_trains)
        elif self.kernel != "torch" and native.supports(obs):
            out = self._forward_native(obs, return_trains)
        else:
            out = self._forward_fused(obs)
        return out if return_trains else out[:2]

    def _forward_native(self, obs: torch.Tensor, return_trains: bool = False):
        # the same schedule as _forward_fused, each layer's T-step loop in one native call; spike-fed layers
        # add only the weight rows of the inputs that spiked (native.spike_linear)
        beta, thr, grad = min(max(self.beta, 0.0), 1.0), self.threshold, torch.is_grad_enabled()
        reset = self.head_reset == "subtract"
        if len(self.hidden) == 2 and not return_trains and (grad or self.inference == "event"):
            # the whole body row by row, leading dims flattened: without gradient the event-driven inference,
            # in training its differentiable twin, whose backward recomputes each row in cache, so no
            # [T, B, N] spike train, membrane or gradient is stored (docs/performance.md, "Sparse training")
            rows = obs.reshape(-1, obs.shape[-1])
            weights = (self.hidden[1].weight, self.hidden[1].bias, *self._head_weights())
            if grad:
                out, counts = native.snn_train_body(
                    self.hidden[0](rows), *weights, self.num_steps, beta, thr, self.surrogate_slope, reset
                )
            else:
                out, counts = native.snn_event_forward(self.hidden[0](rows), *weights, self.num_steps, beta, thr, reset)
            lead = obs.shape[:-1]
            return out.reshape(*lead, out.shape[-1]), counts.reshape(*lead, 2), []
        counts, trains, spikes, constant = [], [], obs, True
        hidden = list(self.hidden)
        if grad and len(hidden) >= 2 and obs.ndim == 2 and not return_trains:
            # training with more hidden layers: layer 1 and its synapses in one kernel that never stores
            # layer 1's [T, B, N1] spike train or membranes (the backward recomputes them from the constant
            # input current); ~1.4x faster than layer by layer (native/_ops.py; docs/performance.md)
            cur, cnt = native.lif_spike_linear(
                hidden[0](obs), hidden[1].weight, hidden[1].bias, self.num_steps, beta, thr, self.surrogate_slope
            )
            counts.append(cnt)
            spikes, constant, hidden = None, False, hidden[1:]
        for layer in hidden:
            if spikes is not None:  # else the fused first layer above gave this layer's current
                cur = layer(spikes) if constant else native.spike_linear(spikes, layer.weight, layer.bias)
            if grad:
                spikes, cnt = native.lif_layer(cur, self.num_steps, beta, thr, self.surrogate_slope, constant)
            else:
                spikes, _, cnt = native.lif_forward(cur, self.num_steps, beta, thr, constant, keep_membrane=False)
            counts.append(cnt.sum(-1))
            trains.append(spikes)
            constant = False
        head_current = native.spike_linear(spikes, *self._head_weights())
        out = native.lif_final_forward(head_current, beta, thr, reset)
        return out, torch.stack(counts, dim=-1), [t.detach() for t in trains]

    def _head_weights(self) -> tuple[torch.Tensor, torch.Tensor]:
        if len(self.heads) == 1:
            return self.heads[0].weight, self.heads[0].bias
        return torch.cat([h.weight for h in self.heads], dim=0), torch.cat([h.bias for h in self.heads], dim=0)

    def _forward_fused(self, obs: torch.Tensor):
        counts, trains = [], []
        # first layer: the input is constant over the T steps, so its current is computed once
        spikes, _ = lif_over_time(
            self.hidden[0](obs), self.num_steps, self.beta, self.threshold, self.spike_fn, constant_input=True
        )
        counts.append(spikes.sum(dim=(0, -1)))
        trains.append(spikes)
        for layer in self.hidden[1:]:
            spikes, _ = lif_over_time(layer(spikes), self.num_steps, self.beta, self.threshold, self.spike_fn)
            counts.append(spikes.sum(dim=(0, -1)))
            trains.append(spikes)
        # all output heads read the same spikes: one matmul and one membrane loop for all their neurons
        head_current = functional.linear(spikes, *self._head_weights())
        out = lif_final_membrane(head_current, self.beta, self.threshold, reset=self.head_reset == "subtract")
        return out, torch.stack(counts, dim=-1), [t.detach() for t in trains]

    def _snntorch_neurons(self) -> list:
        """The reference backend's snnTorch neurons, built per call: they hold only constants of this body, and
        as submodules they would stop the body from being built on ``meta`` (snnTorch's constructor reads
        ``.item()``) and put snnTorch's buffers into every state_dict."""
        return [
            snn.Leaky(
                beta=self.beta,
                threshold=self.threshold,
                spike_grad=self.spike_fn,
                init_hidden=False,
                reset_mechanism="subtract" if i < len(self.hidden) else self.head_reset,
            )
            for i in range(len(self.hidden) + len(self.heads))
        ]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints written before the neurons were built per call hold their constant buffers: not state
        for key in [k for k in state_dict if k.startswith(prefix + "_leaky.")]:
            del state_dict[key]
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _forward_snntorch(self, obs: torch.Tensor, return_trains: bool = False):
        n_hidden = len(self.hidden)
        leaky = [neuron.to(device=obs.device, dtype=obs.dtype) for neuron in self._snntorch_neurons()]
        mems = [lif.init_leaky() for lif in leaky]
        counts = [obs.new_zeros(obs.shape[:-1]) for _ in range(n_hidden)]
        trains: list[list[torch.Tensor]] = [[] for _ in range(n_hidden)]
        head_mems = [None] * len(self.heads)
        for _ in range(self.num_steps):
            x = obs
            for i, layer in enumerate(self.hidden):
                x, mems[i] = leaky[i](layer(x), mems[i])
                counts[i] = counts[i] + x.sum(-1)
                if return_trains:
                    trains[i].append(x.detach())
            for j, head in enumerate(self.heads):
                _, mems[n_hidden + j] = leaky[n_hidden + j](head(x), mems[n_hidden + j])
                head_mems[j] = mems[n_hidden + j]
        stacked = [torch.stack(t) for t in trains] if return_trains else []
        return torch.cat(head_mems, dim=-1), torch.stack(counts, dim=-1), stacked


class AnnBody(nn.Module):
    """The ANN baseline: the same layers and init with ReLU activations; heads are plain linear read-outs."""

    def __init__(
        self,
        in_features: int = 6,
        hidden: Sequence[int] = tuple(DEFAULTS.hidden),
        head_sizes: Sequence[int] = (3, 3),
        init_std: float = DEFAULTS.init_std,
        init_bias: float = DEFAULTS.init_bias,
    ):
        super().__init__()
        self.head_sizes = tuple(int(h) for h in head_sizes)
        sizes = [in_features, *hidden]
        self.hidden = nn.ModuleList(init_linear(nn.Linear(a, b), init_std, init_bias) for a, b in zip(sizes, sizes[1:]))
        self.heads = nn.ModuleList(init_linear(nn.Linear(sizes[-1], h), init_std, init_bias) for h in self.head_sizes)

    @property
    def num_hidden_neurons(self) -> tuple[int, ...]:
        return tuple(layer.out_features for layer in self.hidden)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = obs
        for layer in self.hidden:
            x = functional.relu(layer(x))
        out = torch.cat([head(x) for head in self.heads], dim=-1)
        return out, obs.new_zeros((*obs.shape[:-1], 0))


class GaussianPolicyHead(nn.Module):
    """Body -> (loc, scale, spikes). loc = b*tanh(m_mu) (or m_mu unsquashed), scale = softplus(m_sigma) + 0.03.

    As the reference implementation, NaN in loc/scale maps to a safe value and scale is clamped to
    [min_std, max_std].
    """

    def __init__(
        self,
        body: nn.Module,
        action_dim: int = 3,
        action_bound: float = TaskParams.action_bound,
        squash_mean: bool = DEFAULTS.squash_mean,
        min_std: float = DEFAULTS.min_std,
        max_std: float = DEFAULTS.max_std,
    ):
        super().__init__()
        self.body, self.action_dim, self.action_bound = body, action_dim, float(action_bound)
        self.squash_mean, self.min_std, self.max_std = bool(squash_mean), float(min_std), float(max_std)

    def forward(self, obs: torch.Tensor, return_trains: bool = False):
        body_out = self.body(obs, return_trains=True) if return_trains else self.body(obs)
        out, spikes = body_out[:2]
        loc, scale = self.read_out(out)
        return (loc, scale, spikes, body_out[2]) if return_trains else (loc, scale, spikes)

    def read_out(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The body's head membranes ``[..., 2 * action_dim]`` -> ``(loc, scale)``."""
        m_mu, m_sigma = out[..., : self.action_dim], out[..., self.action_dim :]
        b = self.action_bound
        loc = b * torch.tanh(m_mu) if self.squash_mean else m_mu
        scale = functional.softplus(m_sigma) + self.min_std
        loc = torch.nan_to_num(loc, nan=0.0, posinf=b, neginf=-b)
        scale = torch.nan_to_num(scale, nan=0.1, posinf=self.max_std, neginf=0.1).clamp(self.min_std, self.max_std)
        return loc, scale


class ValueHead(nn.Module):
    """Body -> state value (the final membrane of the value head)."""

    def __init__(self, body: nn.Module):
        super().__init__()
        self.body = body

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out, _ = self.body(obs)
        return out
