"""Build the actor (``ProbabilisticActor``) and critic (``ValueOperator``) from a model config.

:func:`make_agent` returns both with their parts by name (:class:`Agent`); :func:`policy_head` and
:func:`network_body` find a part of any actor or critic built here by its type, never by its position.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from torch import nn

from tensordict.nn import InteractionType, TensorDictModule
from torchrl.data import Unbounded
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from uav_snn_rl.models.spiking import AnnBody, GaussianPolicyHead, SpikingBody, ValueHead

MODELS = ("snn", "ann")
SPIKES_KEY = "actor_spikes"


def _get(cfg: Any, name: str, default):
    return getattr(cfg, name, default) if cfg is not None else default


def make_body(cfg: Any, head_sizes, in_features: int = 6):
    """A spiking (``cfg.name == "snn"``) or ANN body of the paper's shape; ``cfg`` may be None (paper defaults)."""
    name = _get(cfg, "name", "snn")
    if name not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {name!r}")
    common = dict(
        in_features=in_features,
        hidden=tuple(_get(cfg, "hidden", (256, 64))),
        head_sizes=head_sizes,
        init_std=_get(cfg, "init_std", 0.08),
        init_bias=_get(cfg, "init_bias", 0.05),
    )
    if name == "ann":
        return AnnBody(**common)
    return SpikingBody(
        **common,
        num_steps=_get(cfg, "num_steps", 20),
        beta=_get(cfg, "beta", 0.9),
        threshold=_get(cfg, "threshold", 1.0),
        surrogate_slope=_get(cfg, "surrogate_slope", 25.0),
        backend=_get(cfg, "backend", "fused"),
        kernel=_get(cfg, "kernel", "auto"),
        inference=_get(cfg, "inference", "event"),
        head_reset=_get(cfg, "head_reset", "subtract"),
    )


def make_actor(cfg: Any = None, action_dim: int = 3, action_bound: float = 0.7, in_features: int = 6,
               obs_key: str = "observation") -> ProbabilisticActor:
    """Gaussian policy over the raw action u ~ Normal(loc, scale); the sampled u's log-prob is stored as
    ``"action_log_prob"``. A spiking actor also writes its per-layer spike counts to ``"actor_spikes"``."""
    body = make_body(cfg, (action_dim, action_dim), in_features)
    head = GaussianPolicyHead(body, action_dim, action_bound, squash_mean=_get(cfg, "squash_mean", True),
                              min_std=_get(cfg, "min_std", 0.03), max_std=_get(cfg, "max_std", 1.0))
    spiking = isinstance(body, SpikingBody)
    out_keys = ["loc", "scale", SPIKES_KEY] if spiking else ["loc", "scale"]
    module = TensorDictModule(_DropSpikes(head) if not spiking else head, in_keys=[obs_key], out_keys=out_keys)
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=Unbounded(shape=(action_dim,)),
        distribution_class=IndependentNormal,
        distribution_kwargs={"tanh_loc": False},
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


def make_critic(cfg: Any = None, in_features: int = 6, obs_key: str = "observation") -> ValueOperator:
    """State-value critic writing ``"state_value"`` (the value head's final membrane for the SNN)."""
    return ValueOperator(ValueHead(make_body(cfg, (1,), in_features)), in_keys=[obs_key])


@dataclass
class Agent:
    """The actor-critic of one config, with its parts by name."""

    actor: ProbabilisticActor  # writes loc, scale, action, action_log_prob (and actor_spikes for an SNN)
    critic: ValueOperator  # writes state_value
    head: GaussianPolicyHead  # the actor's network: observation -> (loc, scale, spike counts)
    actor_body: nn.Module  # SpikingBody or AnnBody
    critic_body: nn.Module


def make_agent(cfg: Any = None, action_bound: float = 0.7, action_dim: int = 3, in_features: int = 6) -> Agent:
    """The actor and the critic of ``cfg`` (a model config; None: the paper's defaults)."""
    actor = make_actor(cfg, action_dim, action_bound, in_features)
    critic = make_critic(cfg, in_features)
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
