"""Transforms between the raw task and what the agent sees: state normalisation and tanh action scaling."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.envs.transforms import Transform

from uav_snn_rl.envs import dynamics


class _ObservationTransform(Transform):
    """An observation written from env entries: :meth:`observe` (also called by the lean loops on the env's plain
    dict of entries) into ``out_keys[0]``, on steps and resets; its spec is ``Bounded`` [-5, 5] in the shape of
    ``in_keys[0]``'s."""

    def observe(self, outputs) -> torch.Tensor:
        """The observation of an env's outputs (a tensordict or the env's plain dict of entries)."""
        raise NotImplementedError

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self.observe(next_tensordict))
        return next_tensordict

    forward = _call

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Bounded(-5.0, 5.0, shape=spec.shape, dtype=spec.dtype, device=spec.device)
        return observation_spec


class TaskObservationNorm(_ObservationTransform):
    """Writes the spec's task-relative 6-D observation from the raw ``state`` and the ``target_x`` plane.

    ``[(xt - x)/box, (y - cy)/box, (z - cz)/box, vx/v_max, vy/v_max, vz/v_max]``, clipped to [-5, 5], NaN/inf -> 0.
    The raw keys are kept, so reward, events and plots still see the physical state.
    ``compile=True`` runs the formula as one ``torch.compile``d kernel (for large batches; a one-time compile).
    """

    def __init__(
        self,
        params: dynamics.TaskParams | None = None,
        in_keys=("state", "target_x"),
        out_key="observation",
        compile: bool = False,
    ):
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.params = params or dynamics.TaskParams()
        self._normalize = (
            torch.compile(dynamics.observation_from_raw, dynamic=False) if compile else dynamics.observation_from_raw
        )

    def observe(self, outputs) -> torch.Tensor:
        state_key, plane_key = self.in_keys
        return self._normalize(outputs[state_key], outputs[plane_key].squeeze(-1), self.params)


class FeatureNorm(_ObservationTransform):
    """The task family's observation: ``features / scale`` (lengths by the box, speeds by v_max), clipped to
    [-5, 5], NaN/inf -> 0 -- the same normalisation as :class:`TaskObservationNorm`, on the level's features."""

    def __init__(self, scale: torch.Tensor, in_key="features", out_key="observation"):
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))

    def observe(self, outputs) -> torch.Tensor:
        return dynamics.normalize_features(outputs[self.in_keys[0]], self.scale)


class TanhActionScaling(Transform):
    """The policy acts in an unbounded space; the env receives ``bound * tanh(u)``.

    On the inverse path (policy -> env) the raw action ``u`` is squashed; the tensordict the policy wrote
    keeps ``u``, so a log-probability stored with it stays that of ``u`` (never recovered by ``atanh``).
    The forward path (env action -> raw, e.g. for a replay buffer of env-scale actions) is ``atanh``.

    The raw action's spec is ``Bounded`` at ``+-atanh(1 - eps)`` of its dtype: every env action is
    ``bound * tanh(u)`` of some ``u`` in that box (the forward path's ``atanh`` never leaves it), and beyond it
    ``tanh`` moves by less than ``eps``, so a loss that clamps ``u`` to the spec (TD3's target smoothing) or
    samples it (``rand``) stays in the env's action range. The policy's own samples are not clamped.
    """

    invertible = True

    def __init__(self, bound: float = dynamics.TaskParams.action_bound, in_keys_inv=("action",)):
        if not bound > 0:
            raise ValueError(f"bound must be > 0, got {bound!r}")
        super().__init__(
            in_keys=list(in_keys_inv),
            out_keys=list(in_keys_inv),
            in_keys_inv=list(in_keys_inv),
            out_keys_inv=list(in_keys_inv),
        )
        self.bound = float(bound)

    def squash(self, action: torch.Tensor) -> torch.Tensor:
        """Raw action -> env action, ``bound * tanh(u)`` (the inverse path; lean loops call it directly)."""
        return self.bound * torch.tanh(action)

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        return self.squash(action)

    def _apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        eps = torch.finfo(action.dtype).eps
        return torch.atanh((action / self.bound).clamp(-1 + eps, 1 - eps))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # env outputs carry no action: nothing to map on the step path
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """env-scale action -> raw action, for replay buffers or module chains."""
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key in tensordict.keys(True):
                tensordict.set(out_key, self._apply_transform(tensordict.get(in_key)))
        return tensordict

    def transform_action_spec(self, action_spec: TensorSpec) -> TensorSpec:
        if isinstance(action_spec, Composite):
            action_spec = action_spec.clone()
            for key in self.in_keys_inv:
                action_spec[key] = self.transform_action_spec(action_spec[key])
            return action_spec
        dtype = action_spec.dtype
        limit = float(torch.atanh(torch.tensor(1 - torch.finfo(dtype).eps, dtype=dtype)))
        return Bounded(-limit, limit, shape=action_spec.shape, dtype=dtype, device=action_spec.device)
