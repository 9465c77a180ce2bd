"""Build the actor (``ProbabilisticActor``) and critic (``ValueOperator``) from a model config.

:func:`make_agent` returns both with their parts by name (:class:`Agent`); :func:`policy_head` and
:func:`network_body` find a part of any actor or critic built here by its type, never by its position.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs import Compose
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from uav_snn_rl.envs.dynamics import TaskParams
from uav_snn_rl.envs.transforms import TanhActionScaling
from uav_snn_rl.models.config import INFERENCE_MODES, KERNELS, model_config
from uav_snn_rl.models.memory import SpikingMemoryModule, StatefulPolicyHead, StatefulSpikingBody
from uav_snn_rl.models.spiking import AnnBody, GaussianPolicyHead, SpikingBody, ValueHead

# the actor's distribution over the raw action u (the env's transform squashes it): ProbabilisticActor builds it
# from (loc, scale), and the paper collector's lean loop samples the same class the same way. No argument
# validation in its Normal: GaussianPolicyHead already maps NaN to finite values and clamps the scale, so the
# checks never fire, and they cost about as much as the sampling (a paper-protocol decision builds one)
ACTION_DISTRIBUTION = (IndependentNormal, {"tanh_loc": False, "validate_args": False})
SPIKES_KEY = "actor_spikes"  # per-layer spike counts of each decision, [..., L]
TRAINS_KEY = "spike_trains"  # with_spike_trains: the hidden layers' trains, ("spike_trains", "layerL") [..., T, N]


def make_body(
    cfg: Any, head_sizes, in_features: int = 6, kernel: str = KERNELS[0], inference: str = INFERENCE_MODES[0]
):
    """A spiking (``name: snn``) or ANN body of the paper's shape; ``cfg``: see :func:`model_config` (None: the
    defaults). ``kernel`` and ``inference`` are the runtime group's: how an SNN computes, not what."""
    m = model_config(cfg)
    common = dict(
        in_features=in_features,
        hidden=tuple(m.hidden),
        head_sizes=head_sizes,
        init_std=m.init_std,
        init_bias=m.init_bias,
    )
    if m.name == "ann":
        if m.memory != "none":
            raise ValueError(f"model.memory={m.memory} needs model.name=snn (the ANN has no carried state here)")
        return AnnBody(**common)
    if m.memory != "none":
        common.update(memory=m.memory, adapt_decay=m.adapt_decay, adapt_strength=m.adapt_strength)
    return (SpikingBody if m.memory == "none" else StatefulSpikingBody)(
        **common,
        num_steps=m.num_steps,
        beta=m.beta,
        threshold=m.threshold,
        surrogate_slope=m.surrogate_slope,
        backend=m.backend,
        kernel=kernel,
        inference=inference,
        head_reset=m.head_reset,
    )


def make_actor(
    cfg: Any = None,
    action_dim: int | None = None,
    action_bound: float | None = None,
    in_features: int | None = None,
    obs_key: str = "observation",
    env: Any = None,
    **runtime,
) -> ProbabilisticActor:
    """Gaussian policy over the raw action u ~ Normal(loc, scale); the sampled u's log-prob is stored as
    ``"action_log_prob"``. A spiking actor also writes its per-layer spike counts to ``"actor_spikes"``.
    ``env`` (a TorchRL env, e.g. ``make_env(task="full")``): the sizes and the action bound not given are
    read from it (:func:`env_shapes`); without it they are the paper task's (6 inputs, 3 actions).
    ``**runtime``: ``kernel``, ``inference`` (see :func:`make_body`). With ``model.memory`` other than none the
    actor is stateful (:class:`~uav_snn_rl.models.memory.SpikingMemoryModule`: it also reads ``"is_init"`` and
    its state, and writes its next state); its env needs :func:`~uav_snn_rl.models.memory.memory_transforms`."""
    in_features, action_dim, action_bound = env_shapes(env, obs_key, in_features, action_dim, action_bound)
    m = model_config(cfg)
    body = make_body(m, (action_dim, action_dim), in_features, **runtime)
    head_class = StatefulPolicyHead if isinstance(body, StatefulSpikingBody) else GaussianPolicyHead
    head = head_class(body, action_dim, action_bound, squash_mean=m.squash_mean, min_std=m.min_std, max_std=m.max_std)
    if isinstance(head, StatefulPolicyHead):
        return _probabilistic(SpikingMemoryModule(head, obs_key, ["loc", "scale", SPIKES_KEY]), action_dim)
    spiking = isinstance(body, SpikingBody)
    out_keys = ["loc", "scale", SPIKES_KEY] if spiking else ["loc", "scale"]
    module = TensorDictModule(_DropSpikes(head) if not spiking else head, in_keys=[obs_key], out_keys=out_keys)
    return _probabilistic(module, action_dim)


def env_shapes(env: Any, obs_key: str = "observation", in_features=None, action_dim=None, action_bound=None):
    """``(in_features, action_dim, action_bound)``: each given value as it is, the rest from ``env`` (the last
    dim of its ``obs_key`` and action specs; the bound of its :class:`TanhActionScaling`) or, without an env,
    the paper task's (6, 3, its action bound)."""
    if env is not None:
        if in_features is None:
            in_features = env.observation_spec[obs_key].shape[-1]
        if action_dim is None:
            action_dim = env.action_spec.shape[-1]
        if action_bound is None:
            transform = getattr(env, "transform", None)
            parts = list(transform) if isinstance(transform, Compose) else [transform]
            scaling = [t for t in parts if isinstance(t, TanhActionScaling)]
            action_bound = scaling[0].bound if scaling else None
    return (
        6 if in_features is None else int(in_features),
        3 if action_dim is None else int(action_dim),
        TaskParams.action_bound if action_bound is None else float(action_bound),
    )


def with_spike_trains(actor: ProbabilisticActor) -> ProbabilisticActor:
    """The same spiking actor (shared weights) that also writes each hidden layer's spike trains, as
    ``("spike_trains", "layer1")`` ... entries of shape ``[..., T, N_l]`` (for spike statistics)."""
    head = policy_head(actor)
    if not isinstance(head.body, SpikingBody):
        raise ValueError("with_spike_trains needs a spiking actor")
    if isinstance(head, StatefulPolicyHead):
        raise ValueError("with_spike_trains does not write a stateful actor's trains (model.memory other than none)")
    layers = [(TRAINS_KEY, f"layer{i + 1}") for i in range(len(head.body.hidden))]
    module = TensorDictModule(
        _WithTrains(head), in_keys=list(actor.in_keys), out_keys=["loc", "scale", SPIKES_KEY, *layers]
    )
    return _probabilistic(module, head.action_dim)


def _probabilistic(module: TensorDictModule, action_dim: int) -> ProbabilisticActor:
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=Unbounded(shape=(action_dim,)),
        distribution_class=ACTION_DISTRIBUTION[0],
        distribution_kwargs=dict(ACTION_DISTRIBUTION[1]),
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


def make_critic(
    cfg: Any = None, in_features: int | None = None, obs_key: str = "observation", env: Any = None, **runtime
) -> ValueOperator:
    """State-value critic writing ``"state_value"`` (the value head's final membrane for the SNN); ``env``: the
    input size, if not given, from its ``obs_key`` spec (else 6)."""
    in_features = env_shapes(env, obs_key, in_features)[0]
    m = dataclasses.replace(model_config(cfg), memory="none")  # the critic is memoryless (it may read privileged data)
    return ValueOperator(ValueHead(make_body(m, (1,), in_features, **runtime)), in_keys=[obs_key])


@dataclass
class Agent:
    """The actor-critic of one config, with its parts by name."""

    actor: ProbabilisticActor  # writes loc, scale, action, action_log_prob (and actor_spikes for an SNN)
    critic: ValueOperator  # writes state_value
    head: GaussianPolicyHead  # the actor's network: observation -> (loc, scale, spike counts)
    actor_body: nn.Module  # SpikingBody or AnnBody
    critic_body: nn.Module


def make_agent(
    cfg: Any = None,
    action_bound: float | None = None,
    action_dim: int | None = None,
    in_features: int | None = None,
    env: Any = None,
    critic_obs_key: str = "observation",
    critic_in_features: int | None = None,
    **runtime,
) -> Agent:
    """The actor and the critic of ``cfg`` (a model config; None: the paper's defaults); sizes not given come
    from ``env`` as in :func:`make_actor`; ``**runtime``: ``kernel``, ``inference`` (see :func:`make_body`).
    ``critic_obs_key`` / ``critic_in_features``: what the critic reads (an asymmetric critic:
    ``"critic_observation"``), by default the actor's observation."""
    in_features, action_dim, action_bound = env_shapes(env, "observation", in_features, action_dim, action_bound)
    actor = make_actor(cfg, action_dim, action_bound, in_features, **runtime)
    if critic_obs_key == "observation" and critic_in_features is None:
        critic_in_features = in_features
    critic = make_critic(cfg, critic_in_features, critic_obs_key, env, **runtime)
    head = policy_head(actor)
    return Agent(actor, critic, head, head.body, network_body(critic))


def policy_head(actor: nn.Module) -> GaussianPolicyHead:
    """The :class:`GaussianPolicyHead` inside an actor (found by type; ValueError if there is none)."""
    return _find(actor, GaussianPolicyHead, "a GaussianPolicyHead (an actor from make_actor)")


def network_body(module: nn.Module) -> nn.Module:
    """The spiking or ANN body inside an actor, a critic or a head (found by type)."""
    return _find(module, (SpikingBody, AnnBody), "a SpikingBody or AnnBody")


def _find(module: nn.Module, kind, what: str):
    for m in module.modules():
        if isinstance(m, kind):
            return m
    raise ValueError(f"{type(module).__name__} holds no {what}")


class _DropSpikes(GaussianPolicyHead.__base__):  # nn.Module
    """Adapter for bodies without spikes: returns (loc, scale) only."""

    def __init__(self, head):
        super().__init__()
        self.head = head

    @property
    def body(self):
        return self.head.body

    def forward(self, obs):
        loc, scale, _ = self.head(obs)
        return loc, scale


class _WithTrains(nn.Module):
    """A policy head that also returns its hidden spike trains, batch first (``[..., T, N]``)."""

    def __init__(self, head: GaussianPolicyHead):
        super().__init__()
        self.head = head

    def forward(self, obs):
        loc, scale, spikes, trains = self.head(obs, return_trains=True)
        return (loc, scale, spikes, *(t.movedim(0, -2) for t in trains))
