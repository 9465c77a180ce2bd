"""Monte Carlo returns and advantages in TorchRL's value-estimator style (paper sections 3.2.5, 3.4.1).

``R_t = sum_k gamma^k r_{t+k}`` up to the episode's end, ``A_t = R_t - V(s_t)`` with the critic evaluated
without gradient. By default a timeout ends the return as a crash does (the paper's rule: its return stops
there); ``bootstrap_truncated=True`` follows TorchRL's estimators instead and carries ``gamma * V(s_{t+1})`` in
past a ``truncated`` step that is not ``terminated``. Where a batch cuts an episode (the last step of a row is
not done), the ``batch_cut`` option decides: ``"bootstrap"`` adds ``gamma * V(s_T)`` for the unfinished tail,
``"drop"`` marks the tail invalid (``"mc_valid"`` is False there) so the trainer leaves it out of the loss.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives.value import ValueEstimatorBase

BATCH_CUTS = ("bootstrap", "drop")  # where a batch cuts an episode: bootstrap from the critic | drop the tail
ADVANTAGES = ("mc", "gae")  # Monte Carlo return (MonteCarloReturn) | TorchRL's GAE
ADVANTAGE_STATS = ("batch", "running")  # normalise the advantage by this batch's moments | by running ones


def discounted_returns(
    reward: torch.Tensor,
    done: torch.Tensor,
    gamma: float,
    bootstrap: torch.Tensor | None = None,
    carried: torch.Tensor | None = None,
) -> torch.Tensor:
    """Reward-to-go along the time dim (-2) of ``[*B, T, 1]`` tensors, restarting after every ``done``.

    ``bootstrap`` (``[*B, 1]``) is the value carried in past the last step of each row (0 where it is done);
    ``carried`` (``[*B, T, 1]``) the value carried in past a done step (``V(s_{t+1})`` where an episode was
    truncated and is bootstrapped, 0 elsewhere).
    """
    out = torch.empty_like(reward)
    running = torch.zeros_like(reward[..., -1, :]) if bootstrap is None else bootstrap.to(reward.dtype)
    not_done = (~done).to(reward.dtype)
    for t in range(reward.shape[-2] - 1, -1, -1):
        if carried is None:
            running = reward[..., t, :] + gamma * not_done[..., t, :] * running
        else:
            running = reward[..., t, :] + gamma * (not_done[..., t, :] * running + carried[..., t, :])
        out[..., t, :] = running
    return out


def normalize_advantage(
    adv: torch.Tensor, mask: torch.Tensor | None = None, eps: float = 1e-8, min_std: float = 1e-6
) -> torch.Tensor:
    """(A - mean) / (std + eps) with the population std; only centred when std < ``min_std`` (as the paper)."""
    sel = adv if mask is None else adv[mask]
    if sel.numel() == 0:
        return adv
    mean, std = sel.mean(), sel.std(unbiased=False)
    if not torch.isfinite(std) or std < min_std:
        return adv - mean
    return (adv - mean) / (std + eps)


class MonteCarloReturn(ValueEstimatorBase):
    """Writes ``"value_target"`` (the MC return), ``"advantage"`` and, with ``batch_cut="drop"``, ``"mc_valid"``.

    Args:
        gamma: discount factor.
        value_network: the critic (a TensorDict module writing ``"state_value"``).
        batch_cut: ``"bootstrap"`` or ``"drop"`` (see the module docstring).
        average_adv: normalise the advantage over the (valid part of the) batch -- with one episode per
            batch, as in the paper protocol, that is over the episode.
        bootstrap_truncated: False (the paper's rule, the default): a timeout ends the return; True (TorchRL's
            estimators' rule): the return of a ``truncated``, not ``terminated`` step carries ``gamma *
            V(s_{t+1})`` from the critic.
        time_dim: the tensordict's time dim (default: its last batch dim), as in TorchRL's estimators.
        shifted: evaluate ``V(s_t)`` and the few ``V(s_{t+1})`` needed in one call of the critic (TorchRL's
            meaning: the same parameters at t and t+1); False: two calls. The same numbers either way.
    """

    def __init__(
        self,
        *,
        gamma: float,
        value_network,
        batch_cut: str = "bootstrap",
        average_adv: bool = True,
        bootstrap_truncated: bool = False,
        time_dim: int | None = None,
        shifted: bool = False,
        device: torch.device | None = None,
    ):
        super().__init__(value_network=value_network, deactivate_vmap=True, device=device)
        if batch_cut not in BATCH_CUTS:
            raise ValueError(f"batch_cut must be one of {BATCH_CUTS}, got {batch_cut!r}")
        if not 0 < gamma <= 1:
            raise ValueError(f"gamma must lie in (0, 1], got {gamma!r}")
        self.gamma, self.batch_cut, self.average_adv = float(gamma), batch_cut, bool(average_adv)
        self.bootstrap_truncated, self.time_dim, self.shifted = bool(bootstrap_truncated), time_dim, bool(shifted)

    def _value(self, td: TensorDictBase) -> torch.Tensor:
        out = self.value_network(td.select(*self.value_network.in_keys).copy())
        return out.get(self.tensor_keys.value)

    def _next_rows(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``[*B, T]``: the steps whose next state's value enters a return (batch cuts, bootstrapped timeouts)."""
        keys = self.tensor_keys
        done = tensordict.get(("next", keys.done)).squeeze(-1)
        rows = torch.zeros_like(done)
        if self.batch_cut == "bootstrap":
            rows[..., -1] = ~done[..., -1]
        if self.bootstrap_truncated:  # done but not terminated: truncated (TorchRL's estimators read it so too)
            rows |= done & ~tensordict.get(("next", keys.terminated)).squeeze(-1)
        return rows

    def _values(self, tensordict: TensorDictBase, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(V(s_t) [*B, T, 1], V(s_{t+1}) [*B, T, 1], 0 outside rows)``, in one critic call when shifted."""
        in_keys = self.value_network.in_keys
        next_td = tensordict.get("next").select(*in_keys)[rows]
        if self.shifted:
            both = self._value(torch.cat([tensordict.select(*in_keys).reshape(-1), next_td]))
            value, picked = both[: tensordict.numel()].reshape(*tensordict.shape, -1), both[tensordict.numel() :]
        else:
            value = self._value(tensordict)
            picked = self._value(next_td) if bool(rows.any()) else None
        next_value = torch.zeros_like(value)
        if picked is not None:
            next_value[rows] = picked.to(value.dtype)
        return value, next_value

    @torch.no_grad()
    def value_estimate(self, tensordict: TensorDictBase, next_value: torch.Tensor | None = None, **kwargs):
        """The MC return ``[*B, T, 1]`` (time on the last batch dim); ``next_value``: ``V(s_{t+1})`` where a
        return is carried on (see :meth:`_values`), else computed here."""
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward))
        done = tensordict.get(("next", keys.done))
        if next_value is None:
            next_value = self._values(tensordict, self._next_rows(tensordict))[1]
        bootstrap = next_value[..., -1, :] * (~done[..., -1, :])
        carried = next_value * done if self.bootstrap_truncated else None
        return discounted_returns(reward, done, self.gamma, bootstrap, carried)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase, *, params=None, target_params=None) -> TensorDictBase:
        if tensordict.batch_dims < 1:
            raise ValueError("MonteCarloReturn needs data with a time dimension ([*B, T])")
        last = tensordict.batch_dims - 1
        time_dim = last if self.time_dim is None else self.time_dim % tensordict.batch_dims
        if time_dim != last:  # computed with time last, then written back in the caller's layout
            out = self._time_last(tensordict.transpose(time_dim, last))
            for key in (self.tensor_keys.value, self.tensor_keys.value_target, self.tensor_keys.advantage, "mc_valid"):
                if key in out.keys():
                    tensordict.set(key, out.get(key).transpose(time_dim, last))
            return tensordict
        return self._time_last(tensordict)

    def _time_last(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        value, next_value = self._values(tensordict, self._next_rows(tensordict))
        returns = self.value_estimate(tensordict, next_value=next_value)
        tensordict.set(keys.value, value)
        advantage = returns - value
        mask = None
        if self.batch_cut == "drop":
            done = tensordict.get(("next", keys.done))
            # a step is valid if its episode ends inside the batch: some done at or after it in its row
            mask = done.flip(-2).cumsum(-2).flip(-2) > 0
            tensordict.set("mc_valid", mask.squeeze(-1))
        if self.average_adv:
            advantage = normalize_advantage(advantage, mask)
        tensordict.set(keys.value_target, returns)
        tensordict.set(keys.advantage, advantage)
        return tensordict


class RunningAdvantageNorm(torch.nn.Module):
    """Normalises ``"advantage"`` by exponential moving averages of its mean and second moment over the run's
    batches (bias-corrected as Adam's), this batch included, instead of by this batch's own moments.

    Why: with one episode per batch, the batch's own normalisation makes half of every episode's steps
    "worse than expected" even when the whole flight beat the critic; running moments keep that sign and
    still put the advantage on a steady scale. The moments are buffers, so they go into checkpoints.
    """

    def __init__(self, decay: float = 0.99, eps: float = 1e-8):
        super().__init__()
        if not 0 <= decay < 1:
            raise ValueError(f"decay must lie in [0, 1), got {decay!r}")
        self.decay, self.eps = float(decay), float(eps)
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("second", torch.zeros((), dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.int64))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        adv = tensordict.get("advantage")
        sel = adv[tensordict.get("mc_valid")] if "mc_valid" in tensordict.keys() else adv
        if sel.numel() == 0:
            return tensordict
        d = self.decay
        x = sel.double()
        self.mean.mul_(d).add_((1 - d) * x.mean())
        self.second.mul_(d).add_((1 - d) * x.square().mean())
        self.count.add_(1)
        correction = 1 - d ** int(self.count)
        mean = self.mean / correction
        std = (self.second / correction - mean.square()).clamp_min(0).sqrt()
        scale = std + self.eps if std >= 1e-6 else 1.0  # only centred while the moments say "constant" (as above)
        tensordict.set("advantage", ((adv - mean) / scale).to(adv.dtype))
        return tensordict


class NormalizedReturns:
    """An advantage module followed by :class:`RunningAdvantageNorm`: called as the module alone is."""

    def __init__(self, estimator, norm: RunningAdvantageNorm):
        self.estimator, self.norm = estimator, norm

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.norm(self.estimator(tensordict))
