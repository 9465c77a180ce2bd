"""Spiking (and ANN) actor-critic modules as TensorDict modules, usable in any TorchRL graph."""

from uav_snn_rl.models.factory import Agent, make_actor, make_agent, make_body, make_critic, network_body, policy_head
from uav_snn_rl.models.memory import SpikingMemoryModule, StatefulSpikingBody, memory_transforms
from uav_snn_rl.models.spiking import AnnBody, GaussianPolicyHead, SpikingBody, ValueHead

__all__ = [
    "Agent",
    "AnnBody",
    "GaussianPolicyHead",
    "SpikingBody",
    "SpikingMemoryModule",
    "StatefulSpikingBody",
    "ValueHead",
    "make_actor",
    "make_agent",
    "make_body",
    "make_critic",
    "memory_transforms",
    "network_body",
    "policy_head",
]
