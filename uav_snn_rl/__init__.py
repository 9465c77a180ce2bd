"""uav-snn-rl: spiking actor-critic PPO for UAV window flight, as a TorchRL modular pipeline.

Importing the package registers the gymnasium environment ``UAVWindow-v0``.
"""

import gymnasium as _gym

__version__ = "0.1.0"


def load_policy(path: str, deterministic: bool = True, normalized: bool = False):
    """A trained policy as a callable for any level and body: what its env returns (physical units;
    ``normalized=True``: the normalised observation) -> the body's action (see :mod:`uav_snn_rl.policy`)."""
    from uav_snn_rl.policy import load_policy as _load

    return _load(path, deterministic, normalized)


def load_actor(path: str):
    """``(actor, env spec, checkpoint dict)``: a checkpoint's TorchRL actor, in eval mode, and the
    :class:`~uav_snn_rl.envs.EnvSpec` it was trained on (``spec.make_env()`` builds that env)."""
    from uav_snn_rl.policy import load_actor as _load

    return _load(path)


if "UAVWindow-v0" not in _gym.registry:
    _gym.register(id="UAVWindow-v0", entry_point="uav_snn_rl.envs.gym_env:make_gym_env")
