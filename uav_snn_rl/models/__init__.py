"""Spiking (and ANN) actor-critic modules as TensorDict modules, usable in any TorchRL graph."""

from uav_snn_rl.models.factory import make_actor, make_body, make_critic
from uav_snn_rl.models.spiking import AnnBody, GaussianPolicyHead, SpikingBody, ValueHead

__all__ = ["AnnBody", "GaussianPolicyHead", "SpikingBody", "ValueHead", "make_actor", "make_body", "make_critic"]
