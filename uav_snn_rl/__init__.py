"""uav-snn-rl: spiking actor-critic PPO for UAV window flight, as a TorchRL modular pipeline.

Importing the package registers the gymnasium environment ``UAVWindow-v0``.
"""

import gymnasium as _gym

__version__ = "0.1.0"


def load_policy(path: str, deterministic: bool = True):
    """A trained policy as a callable, raw state -> env action (see :mod:`uav_snn_rl.policy`)."""
    from uav_snn_rl.policy import load_policy as _load

    return _load(path, deterministic)


if "UAVWindow-v0" not in _gym.registry:
    _gym.register(id="UAVWindow-v0", entry_point="uav_snn_rl.envs.gym_env:make_gym_env")
