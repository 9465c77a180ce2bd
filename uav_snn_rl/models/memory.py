"""A spiking actor that carries its state from one decision to the next, in TorchRL's recurrent conventions.

The memoryless body (:class:`~uav_snn_rl.models.spiking.SpikingBody`) starts every decision from rest. A
:class:`StatefulSpikingBody` starts it from the state the previous decision ended in (docs/memory.md):

* ``membrane``: every LIF membrane (hidden layers and heads) carries over with its leak, and the first internal
  step's reset is the spike the carried membrane stands for, ``H(u - threshold)``;
* ``recurrent``: the same, plus recurrent synapses ``V_l`` on each hidden layer, fed by the layer's spikes of
  the previous internal step (across decisions: the spikes of the carried membranes, so no extra state);
* ``adaptive``: the same membranes, plus an adaptive threshold per hidden neuron (LSNN, Bellec et al. 2018):
  ``a_t = rho a_{t-1} + (1 - rho) s_{t-1}``, ``theta_t = threshold + b a_t``, ``s_t = H(u_t - theta_t)``, the
  reset subtracting the threshold the neuron fired at; ``a`` is carried too.

From the zero state a ``membrane`` decision computes exactly what the memoryless body computes (the same float
operations on the first step: ``0 * beta + I`` and a zero reset), so the two agree on an episode's first
decision bit for bit; ``recurrent`` with zero recurrent weights and ``adaptive`` with ``adapt_strength=0`` do
too (within a decision their previous-step spikes and adaptation act from the second internal step on).

:class:`SpikingMemoryModule` is the TensorDict module around it, modelled on
``torchrl.modules.GRUModule``: the state lives in the tensordict under ``("recurrent_state", name)`` (output at
``("next", "recurrent_state", name)``), ``make_tensordict_primer()`` gives the env's ``TensorDictPrimer``, the
state is zeroed where ``is_init`` (``InitTracker``) is True, and in recurrent mode (TorchRL's
``set_recurrent_mode`` context, which every TorchRL loss enters) the last batch dim is time.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torch.nn import functional
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, InitTracker, TensorDictPrimer
from torchrl.modules import recurrent_mode

from uav_snn_rl.models import native
from uav_snn_rl.models.config import DEFAULTS, MEMORY
from uav_snn_rl.models.lif import _membrane_step
from uav_snn_rl.models.spiking import GaussianPolicyHead, SpikingBody

STATE_KEY = "recurrent_state"  # the tensordict entry holding the carried state, one sub-entry per tensor


def _spike(x: torch.Tensor, spike_fn, grad: bool) -> torch.Tensor:
    return spike_fn(x) if grad else (x > 0).to(x.dtype)


def hidden_layer_with_state(
    current: torch.Tensor,
    constant: bool,
    num_steps: int,
    beta: float,
    threshold: float,
    spike_fn,
    mem: torch.Tensor,
    adapt: torch.Tensor | None = None,
    recurrent: torch.Tensor | None = None,
    decay: float = 0.0,
    strength: float = 0.0,
    synapses=functional.linear,
):
    """One hidden LIF layer over ``num_steps`` steps from membrane ``mem`` ``[..., N]`` (and, adaptive,
    adaptation ``adapt``; recurrent, the weight ``recurrent [N, N]`` of its own previous spikes).

    ``current``: ``[..., N]`` when ``constant`` (the first layer), else ``[T, ..., N]``. ``synapses``: how the
    recurrent current is summed (``native.spike_linear``: the kernels' order). Returns ``(spikes [T, ..., N],
    final membrane, final adaptation or None)``.
    """
    zero = None if recurrent is None else recurrent.new_zeros(recurrent.shape[0])
    grad = torch.is_grad_enabled()
    theta = threshold if adapt is None else threshold + strength * adapt
    prev = _spike(mem - theta, spike_fn, grad)  # the spike the carried membrane stands for (0 from rest)
    spikes = []
    for t in range(num_steps):
        reset = prev.detach()
        if adapt is not None:
            sub = reset * theta.detach()  # the threshold the neuron fired at
            adapt = decay * adapt + (1.0 - decay) * prev
            theta = threshold + strength * adapt
        cur = current if constant else current[t]
        if recurrent is not None:
            cur = cur + synapses(prev, recurrent, zero)
        if adapt is not None:
            mem = beta * mem + cur - sub
        else:
            mem = _membrane_step(mem, cur, reset, beta, threshold)
        prev = _spike(mem - theta, spike_fn, grad)
        spikes.append(prev)
    return torch.stack(spikes, dim=0), mem, adapt


def head_layer_with_state(current: torch.Tensor, beta: float, threshold: float, reset: bool, mem: torch.Tensor):
    """Output heads ``[T, ..., H]`` read out as their final membrane, from membrane ``mem`` (see
    :func:`~uav_snn_rl.models.lif.lif_final_membrane`)."""
    spiked = (mem.detach() - threshold > 0).to(mem.dtype) if reset else None
    for cur in current.unbind(0):
        mem = _membrane_step(mem, cur, spiked, beta, threshold)
        if reset:
            spiked = (mem.detach() - threshold > 0).to(mem.dtype)
    return mem


class StatefulSpikingBody(SpikingBody):
    """A :class:`SpikingBody` whose decisions start from a carried state (``memory``: membrane | recurrent |
    adaptive). ``step(obs, state)`` -> ``(head membranes, spike counts, new state)``; the state is a tuple of
    tensors named by :attr:`state_names`, shaped ``[..., n]`` as :attr:`state_sizes` says. ``forward(obs)``
    runs one decision from rest (the memoryless body's read-out, for code that holds no state).

    With the native kernels a two-hidden-layer body runs the row-by-row kernels with the state as their input and
    output, in inference and training (gradients through the state included): ``membrane`` as the memoryless
    kernels' stateful twin, ``recurrent`` and ``adaptive`` through ``snn_memory_forward`` / ``_backward``. Other
    bodies (and ``return_trains``) run the torch loop, with the kernels' event-driven synapses when native, which
    sums in the kernels' order (the same bits).
    """

    def __init__(
        self,
        *args,
        memory: str = "membrane",
        adapt_decay: float = DEFAULTS.adapt_decay,
        adapt_strength: float = DEFAULTS.adapt_strength,
        **kwargs,
    ):
        super().__init__(*args, **kwargs)
        if memory not in MEMORY[1:]:
            raise ValueError(f"a stateful body's memory must be one of {MEMORY[1:]}, got {memory!r}")
        if self.backend != "fused":
            raise ValueError(f"model.memory={memory} needs model.backend=fused, got {self.backend!r}")
        if not 0 <= adapt_decay < 1:
            raise ValueError(f"model.adapt_decay={adapt_decay!r} is invalid: must be in [0, 1)")
        if adapt_strength < 0:
            raise ValueError(f"model.adapt_strength={adapt_strength!r} is invalid: must be >= 0")
        self.memory, self.adapt_decay, self.adapt_strength = memory, float(adapt_decay), float(adapt_strength)
        # built after every layer of the memoryless body, so those draw the same initial values
        std = kwargs.get("init_std", DEFAULTS.init_std)
        self.recurrent = nn.ParameterList(
            nn.Parameter(torch.empty(n, n).normal_(0.0, std)) for n in self.num_hidden_neurons if memory == "recurrent"
        )

    @property
    def state_names(self) -> tuple[str, ...]:
        n = len(self.hidden)
        names = [f"mem{i + 1}" for i in range(n)] + ["mem_head"]
        return tuple(names + ([f"adapt{i + 1}" for i in range(n)] if self.memory == "adaptive" else []))

    @property
    def state_sizes(self) -> tuple[int, ...]:
        sizes = [*self.num_hidden_neurons, sum(self.head_sizes)]
        return tuple(sizes + (list(self.num_hidden_neurons) if self.memory == "adaptive" else []))

    def initial_state(self, obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(obs.new_zeros((*obs.shape[:-1], n)) for n in self.state_sizes)

    def forward(self, obs: torch.Tensor, return_trains: bool = False):
        out = self.step(obs, self.initial_state(obs), return_trains)
        return (out[0], out[1], out[3]) if return_trains else out[:2]

    def step(self, obs: torch.Tensor, state, return_trains: bool = False):
        """One decision from ``state``: ``(head membranes, counts, new state)`` (and the hidden spike trains)."""
        use_native = self.kernel != "torch" and native.supports(obs) and len(self.hidden) == 2 and not return_trains
        if use_native and self.memory == "membrane":
            return self._step_native(obs, state)
        if use_native:  # recurrent, adaptive
            return self._step_native_memory(obs, state)
        return self._step_torch(obs, state, return_trains)

    def _step_native(self, obs: torch.Tensor, state):
        lead = obs.shape[:-1]
        rows = obs.reshape(-1, obs.shape[-1])
        flat = [s.reshape(-1, s.shape[-1]) for s in state]
        weights = (self.hidden[1].weight, self.hidden[1].bias, *self._head_weights())
        beta = min(max(self.beta, 0.0), 1.0)
        out, counts, m1, m2 = native.snn_body_with_state(
            self.hidden[0](rows), *flat, *weights, self.num_steps, beta, self.threshold, self.surrogate_slope,
            self.head_reset == "subtract",
        )  # fmt: skip
        new = tuple(t.reshape(*lead, t.shape[-1]) for t in (m1, m2, out))
        return new[2], counts.reshape(*lead, 2), new

    def _step_native_memory(self, obs: torch.Tensor, state):
        lead = obs.shape[:-1]
        flat = [s.reshape(-1, s.shape[-1]) for s in state]
        adaptive = self.memory == "adaptive"
        out, counts, *new = native.snn_memory_forward(
            self.hidden[0](obs.reshape(-1, obs.shape[-1])), tuple(flat[:3]), tuple(flat[3:]) if adaptive else None,
            tuple(self.recurrent) if self.memory == "recurrent" else None,
            self.hidden[1].weight, self.hidden[1].bias, *self._head_weights(), self.num_steps,
            min(max(self.beta, 0.0), 1.0), self.threshold, self.adapt_decay, self.adapt_strength,
            self.head_reset == "subtract", self.surrogate_slope,
        )  # fmt: skip
        new = (new[0], new[1], out, *(new[2:] if adaptive else []))
        new = tuple(t.reshape(*lead, t.shape[-1]) for t in new)
        return new[2], counts.reshape(*lead, 2), new

    def _step_torch(self, obs: torch.Tensor, state, return_trains: bool = False):
        n = len(self.hidden)
        beta = min(max(self.beta, 0.0), 1.0)
        mems, adapts = list(state[: n + 1]), list(state[n + 1 :]) or [None] * n
        # spike-fed synapses: with the native kernels the event-driven sum (the row-by-row kernel's order)
        synapses = native.spike_linear if self.kernel != "torch" and native.supports(obs) else functional.linear
        counts, trains, x, constant = [], [], self.hidden[0](obs), True
        for i in range(n):
            if i > 0:
                x = synapses(x, self.hidden[i].weight, self.hidden[i].bias)
            rec = self.recurrent[i] if self.memory == "recurrent" else None
            x, mems[i], adapts[i] = hidden_layer_with_state(
                x, constant, self.num_steps, beta, self.threshold, self.spike_fn, mems[i], adapts[i], rec,
                self.adapt_decay, self.adapt_strength, synapses,
            )  # fmt: skip
            counts.append(x.sum(dim=(0, -1)))
            trains.append(x.detach())
            constant = False
        head_current = synapses(x, *self._head_weights())
        out = head_layer_with_state(head_current, beta, self.threshold, self.head_reset == "subtract", mems[n])
        new = (*mems[:n], out, *(adapts if self.memory == "adaptive" else []))
        result = (out, torch.stack(counts, dim=-1), new)
        return (*result, trains) if return_trains else result


class StatefulPolicyHead(GaussianPolicyHead):
    """A :class:`GaussianPolicyHead` over a :class:`StatefulSpikingBody`: ``step(obs, state)`` ->
    ``(loc, scale, spike counts, new state)``; ``forward(obs)`` is one decision from rest."""

    def step(self, obs: torch.Tensor, state):
        out, spikes, new = self.body.step(obs, state)
        loc, scale = self.read_out(out)
        return loc, scale, spikes, new


class SpikingMemoryModule(TensorDictModuleBase):
    """The TensorDict module of a stateful spiking policy, in ``torchrl.modules.GRUModule``'s conventions.

    ``in_keys``: the observation, the state entries ``(state_key, name)`` and ``"is_init"``; ``out_keys``:
    ``out_keys`` (``loc``, ``scale``, the spike counts) and ``("next", state_key, name)``. Sequential mode (the
    default) runs one decision per element of any batch shape; recurrent mode (``torchrl.modules.
    set_recurrent_mode(True)``, which TorchRL's losses enter, or ``default_recurrent_mode=True``, or
    :meth:`set_recurrent_mode`) reads ``[..., L]`` tensordicts whose last dim is time: it starts from the state
    stored at the first step and loops over the L decisions, zeroing the state wherever ``is_init`` is True,
    and writes every step's next state. Missing state entries are zeros; ``is_init`` is required (KeyError), as
    ``GRUModule`` requires it: code that calls the actor without it would otherwise fly it without its memory.
    """

    def __init__(
        self,
        head: StatefulPolicyHead,
        in_key="observation",
        out_keys=("loc", "scale", "actor_spikes"),
        state_key: str = STATE_KEY,
        default_recurrent_mode: bool = False,
    ):
        super().__init__()
        self.module = head  # named as TensorDictModule's: a memoryless actor's state_dict keys
        self.state_keys = [(state_key, name) for name in head.body.state_names]
        self.in_keys = [in_key, *self.state_keys, "is_init"]
        self.out_keys = [*out_keys, *(("next", *k) for k in self.state_keys)]
        self._recurrent_mode = bool(default_recurrent_mode)

    @property
    def recurrent_mode(self) -> bool:
        mode = recurrent_mode()
        return self._recurrent_mode if mode is None else bool(mode)

    def set_recurrent_mode(self, mode: bool = True) -> SpikingMemoryModule:
        """A copy (sharing the parameters) whose default mode is ``mode`` (TorchRL's own context manager,
        ``torchrl.modules.set_recurrent_mode``, overrides it either way)."""
        out = copy.copy(self)
        out._recurrent_mode = bool(mode)
        return out

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """The env transform that declares the state in the env's specs and zeros it at every reset."""
        sizes = self.module.body.state_sizes
        entries = Composite({name: Unbounded(shape=(n,)) for (_, name), n in zip(self.state_keys, sizes)})
        spec = Composite({self.state_keys[0][0]: entries})
        return TensorDictPrimer(spec, expand_specs=True)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = tensordict.shape
        if self.recurrent_mode and tensordict.ndim == 0:
            raise ValueError("SpikingMemoryModule in recurrent mode needs a tensordict with a time dim")
        lead = (-1, shape[-1]) if self.recurrent_mode else (-1, 1)  # [B, L] sequences; sequential: L = 1
        obs = tensordict.get(self.in_keys[0])
        obs = obs.reshape(*lead, obs.shape[-1])
        stored = [tensordict.get(k, None) for k in self.state_keys]
        is_init = tensordict.get("is_init", None)
        if is_init is None:  # as GRUModule: without it every decision would silently start from rest, or never
            raise KeyError("SpikingMemoryModule needs 'is_init': append memory_transforms(actor) to the env")
        if stored[0] is None:
            state = self.module.body.initial_state(obs[:, 0])
        else:  # the state stored at each sequence's first step (recurrent mode: the later ones are recomputed)
            state = tuple(s.reshape(*lead, s.shape[-1])[:, 0].to(obs.dtype) for s in stored)
        is_init = is_init.reshape(*lead, 1)
        outs, states = [], []
        for t in range(obs.shape[1]):
            reset = is_init[:, t]
            state = tuple(s.masked_fill(reset, 0.0) for s in state)
            *out, state = self.module.step(obs[:, t].contiguous(), state)  # one layout: the same GEMM path either mode
            outs.append(out)
            states.append(state)
        for key, values in zip(self.out_keys, [*zip(*outs), *zip(*states)]):
            value = values[0].unsqueeze(1) if len(values) == 1 else torch.stack(values, dim=1)
            tensordict.set(key, value.reshape(*shape, value.shape[-1]))
        return tensordict


def memory_transforms(actor: nn.Module) -> Compose:
    """What an env needs for ``actor``: ``Compose(InitTracker(), primer)`` for a stateful actor (its primer, from
    every :class:`SpikingMemoryModule` inside it), an empty ``Compose()`` for a memoryless one."""
    primers = [m.make_tensordict_primer() for m in actor.modules() if isinstance(m, SpikingMemoryModule)]
    return Compose(InitTracker(), *primers) if primers else Compose()
