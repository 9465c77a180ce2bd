"""The model's science settings, declared once: the config schema, the defaults of the factory and of the
bodies, and every choice set. How fast a model runs (kernels, inference path, compile) is not here: those
switches are arguments of the bodies, set from the ``runtime`` config group.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, List

MODELS = ("snn", "ann")
BACKENDS = ("fused", "snntorch")  # fused: layer-by-layer LIF (fast) | snntorch: step-by-step snntorch.Leaky (reference)
KERNELS = ("auto", "native", "torch")  # the fused LIF loop: native C (auto: if it builds) | torch
INFERENCE_MODES = ("event", "dense")  # the no-grad forward: row by row (event-driven) | layer by layer; same bits
HEAD_RESETS = ("subtract", "none")  # output heads: fire and reset (paper) | leaky integrators
CRITIC_INPUTS = ("observation", "privileged")  # what the critic reads: the actor's observation | that + privileged
# what the actor carries from one decision to the next (docs/memory.md): nothing (the paper) | its membranes |
# membranes and recurrent synapses | membranes and adaptive thresholds
MEMORY = ("none", "membrane", "recurrent", "adaptive")

# speed-only settings that older checkpoints kept in their model config (now in the runtime group)
_LEGACY_RUNTIME_KEYS = ("kernel", "inference", "compile")


@dataclass
class ModelConfig:
    name: str = "snn"  # snn | ann
    num_steps: int = 20  # T, internal SNN steps per decision
    beta: float = 0.9  # LIF leak
    threshold: float = 1.0  # LIF threshold (subtract reset)
    surrogate_slope: float = 25.0  # fast-sigmoid surrogate slope
    hidden: List[int] = field(default_factory=lambda: [256, 64])  # hidden layer sizes
    init_std: float = 0.08  # weights ~ N(0, init_std)
    init_bias: float = 0.05  # biases = init_bias
    head_reset: str = "subtract"  # output heads' LIF: subtract (paper: they fire and reset) | none (leaky integrator)
    squash_mean: bool = True  # mean = bound * tanh(m) as the paper (then squashed again by the env transform)
    min_std: float = 0.03  # std = softplus(m) + min_std, clamped to [min_std, max_std]
    max_std: float = 1.0  # the std's upper clamp (see min_std)
    backend: str = "fused"  # fused (layer-by-layer LIF) | snntorch (step-by-step snntorch.Leaky)
    critic_input: str = "observation"  # observation | privileged (a level's critic also sees layout, wind, delay)
    memory: str = "none"  # none (every decision from rest) | membrane | recurrent | adaptive: the actor's carried state
    adapt_decay: float = 0.99  # memory=adaptive: threshold adaptation's decay per internal step, in [0, 1)
    adapt_strength: float = 1.8  # memory=adaptive: threshold = threshold + adapt_strength * adaptation, >= 0


DEFAULTS = ModelConfig()
CHOICES = {
    "name": MODELS,
    "backend": BACKENDS,
    "head_reset": HEAD_RESETS,
    "critic_input": CRITIC_INPUTS,
    "memory": MEMORY,
}


def model_config(cfg: Any = None) -> ModelConfig:
    """A :class:`ModelConfig` from None (the defaults), a mapping, an OmegaConf node or any object with some of
    its fields as attributes; an unknown key or a bad choice is a ValueError naming it."""
    if cfg is None or isinstance(cfg, ModelConfig):
        return cfg or ModelConfig()
    names = [f.name for f in dataclasses.fields(ModelConfig)]
    if hasattr(cfg, "items"):
        from omegaconf import OmegaConf

        values = dict(OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else cfg)
        for key in _LEGACY_RUNTIME_KEYS:
            values.pop(key, None)
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"model.{unknown[0]} is not a model setting (known: {', '.join(names)})")
    else:
        values = {n: getattr(cfg, n) for n in names if hasattr(cfg, n)}
    out = ModelConfig(**values)
    for key, allowed in CHOICES.items():
        if getattr(out, key) not in allowed:
            raise ValueError(f"model.{key}={getattr(out, key)!r} is invalid: must be one of {', '.join(allowed)}")
    for key, ok, rule in (
        ("adapt_decay", 0 <= out.adapt_decay < 1, "in [0, 1)"),
        ("adapt_strength", out.adapt_strength >= 0, ">= 0"),
    ):
        if not ok:
            raise ValueError(f"model.{key}={getattr(out, key)!r} is invalid: must be {rule}")
    return out
