"""Symmetry copies of a PPO batch (issue 26, lever 2; ``algorithm.mirror``).

Every level of the task family is symmetric under y -> 2 cy0 - y and z -> 2 cz0 - z about the box's centre
lines: the ranges, the start, the walls' sides, the wind and the noise are drawn symmetrically, and the point
mass has no gravity. So the mirror image of a collected flight is a flight of the same env, as likely under the
mirrored behaviour policy as the flight itself under the behaviour policy. A copy of the batch with mirrored
observations and actions, the *original* log-probabilities, advantages and returns, is then on-policy data for
the mirrored policy, and PPO's ratio ``pi(Ma | Ms) / pi_old(a | s)`` pulls the policy towards the symmetric one
(Mittal et al., "Symmetry considerations for learning task symmetric robot policies", ICRA 2024, do the same for
legged robots). The critic's targets are the same returns: it learns V(Ms) = V(s).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from uav_snn_rl.envs.observations import feature_mirror
from uav_snn_rl.envs.tasks import TaskConfig, is_paper

_AXIS = {"y": 1, "z": 2}
# the paper task's 6-D observation [(xt - x), (y - cy), (z - cz), vx, vy, vz] / scale
_PAPER_NEGATED = {"y": (1, 4), "z": (2, 5)}


class Mirror:
    """One element of the symmetry group: ``obs[..., index] * sign`` and the action with ``action_sign``."""

    def __init__(self, sign: torch.Tensor, index: torch.Tensor, action_sign: torch.Tensor):
        self.sign, self.index, self.action_sign = sign, index, action_sign

    def __call__(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        dev = obs.device  # the maps are built on the CPU; the batch lives on env.device
        return obs[..., self.index.to(dev)] * self.sign.to(dev), action * self.action_sign.to(dev)


def _axis_mirror(task: TaskConfig | None, axis: str, action_dim: int = 3) -> Mirror:
    if is_paper(task):
        sign, index = torch.ones(6), torch.arange(6)
        sign[list(_PAPER_NEGATED[axis])] = -1.0
    else:
        sign, index = feature_mirror(task, axis)
    action_sign = torch.ones(action_dim)
    action_sign[_AXIS[axis]] = -1.0
    return Mirror(sign, index, action_sign)


def _compose(a: Mirror, b: Mirror) -> Mirror:
    # (b after a)(obs) = (obs[a.index] * a.sign)[b.index] * b.sign
    return Mirror(a.sign[b.index] * b.sign, a.index[b.index], a.action_sign * b.action_sign)


def mirrors_of(task: TaskConfig | None, mirror: str) -> list[Mirror]:
    """The non-identity group elements ``algorithm.mirror`` asks for (none: empty; yz: y, z and both)."""
    if mirror == "none":
        return []
    axes = [_axis_mirror(task, a) for a in mirror]
    return axes + ([_compose(axes[0], axes[1])] if len(axes) == 2 else [])


def with_mirrored_copies(flat: TensorDictBase, mirrors: list[Mirror], keys) -> TensorDictBase:
    """``flat`` (a flat batch with its advantages and returns) followed by one mirrored copy per element of
    ``mirrors``, each keeping ``keys`` (what the loss reads) with the observation and the action mirrored."""
    if not mirrors:
        return flat
    base = flat.select(*keys)
    obs, action = base.get("observation"), base.get("action")
    copies = [base]
    for m in mirrors:
        copy = base.clone(False)  # shares the untouched entries (log-prob, advantage, returns)
        mobs, maction = m(obs, action)
        copy.set("observation", mobs)
        copy.set("action", maction)
        copies.append(copy)
    return torch.cat(copies, 0)
