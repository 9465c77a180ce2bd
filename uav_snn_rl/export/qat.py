"""Quantisation-aware fine-tuning: the actor's int8 weights taught to act as its float32 self.

The student is a copy of the actor whose every weight is seen through straight-through int8 rounding
(``W + (q(W) - W).detach()``, :func:`~uav_snn_rl.export.quantize.quantize_weight`'s per-layer symmetric scheme):
the forward pass runs the int8 network, the gradient reaches the float weights as if there were no rounding.
It is trained by distillation, DAgger style: each round flies the *student* (deterministic, int8) through the
level's **training** ranges, and its loss is the squared difference of its env action ``b*tanh(u)`` to the float32
actor's on those observations (so it learns to recover on the states its own errors lead to). The held-out
ranges are never seen. The result is a checkpoint whose float weights quantise to the fine-tuned int8 policy.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils import parametrize


class Int8STE(nn.Module):
    """Straight-through per-layer symmetric int8 rounding of a weight. ``group``: layers that are one layer when
    deployed (the two output heads, merged into one NIR node): the scale is the largest weight of them all."""

    def __init__(self, group: list[nn.Linear] | None = None):
        super().__init__()
        self._group = group or []  # a plain list: not submodules (no cycle in the module tree)

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        peaks = [w.detach().abs().max()] + [_latent(g).detach().abs().max() for g in self._group]
        scale = (torch.stack(peaks).max() / 127).clamp_min(1e-12)
        q = torch.clamp(torch.round(w / scale), -127, 127) * scale
        return w + (q - w).detach()


def int8_student(actor):
    """A copy of ``actor`` whose body's and heads' Linear weights pass through :class:`Int8STE` (the heads with
    one scale, as :func:`~uav_snn_rl.export.quantize.quantize_graph` and ``FixedPointBody`` quantise them)."""
    from uav_snn_rl.models import policy_head

    student = copy.deepcopy(actor)
    body = policy_head(student).body
    for layer in body.hidden:
        parametrize.register_parametrization(layer, "weight", Int8STE())
    heads = list(body.heads)
    for layer in heads:
        parametrize.register_parametrization(layer, "weight", Int8STE([h for h in heads if h is not layer]))
    return student


def _latent(layer: nn.Linear) -> torch.Tensor:
    """A layer's float weight (under a parametrization: the original it rounds)."""
    return layer.parametrizations.weight.original if parametrize.is_parametrized(layer, "weight") else layer.weight


def _observations(student, spec, episodes: int, seed: int) -> torch.Tensor:
    """The observations the deterministic student meets on its env's training ranges at the opening size 20
    (the checkpoint's level and body), [N, F]."""
    from tensordict.nn import InteractionType, set_interaction_type
    from torchrl.envs.utils import step_mdp

    from uav_snn_rl.envs.dynamics import FINAL_WINDOW_SIZE

    env = spec.evaluation("train").make_env(episodes, seed=seed, window_size=FINAL_WINDOW_SIZE)
    td, seen, active = env.reset(), [], torch.ones(episodes, dtype=torch.bool)
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        for _ in range(spec.params.max_steps):
            seen.append(td["observation"][active])
            td = env.step(student(td))
            active &= ~td["next", "done"].squeeze(-1)
            if not bool(active.any()):
                break
            td = step_mdp(td)
    return torch.cat(seen)


def finetune_int8(actor, spec, rounds: int = 4, episodes: int = 256, steps: int = 150, lr: float = 1e-4):
    """Distil ``actor`` into its int8 student (see the module docstring) on the env of ``spec`` (an
    :class:`~uav_snn_rl.envs.EnvSpec`, the checkpoint's: its physics, level and body); returns (fine-tuned actor
    with plain float weights, per round the mean squared env-action difference on its observations before and
    after its steps)."""
    from uav_snn_rl.models import policy_head

    student = int8_student(actor)
    teacher, head = policy_head(actor), policy_head(student)
    bound = teacher.action_bound
    opt = torch.optim.Adam(head.parameters(), lr=lr)
    gen, history = torch.Generator().manual_seed(0), []
    for r in range(rounds):
        obs = _observations(student, spec, episodes, seed=1000 + r)
        with torch.no_grad():
            target = bound * torch.tanh(teacher(obs)[0])
        history.append([_mse(head, obs, target, bound)])
        for _ in range(steps):
            idx = torch.randint(0, obs.shape[0], (min(2048, obs.shape[0]),), generator=gen)
            loss = ((bound * torch.tanh(head(obs[idx])[0]) - target[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        history[-1].append(_mse(head, obs, target, bound))
    body = head.body
    for layer in [*body.hidden, *body.heads]:  # keep the float weights (their int8 rounding is the policy)
        parametrize.remove_parametrizations(layer, "weight", leave_parametrized=False)
    return student.eval(), history


@torch.no_grad()
def _mse(head, obs, target, bound: float) -> float:
    return float(((bound * torch.tanh(head(obs)[0]) - target) ** 2).mean())
