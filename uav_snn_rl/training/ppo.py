"""One PPO update, top to bottom: returns -> (optional lr schedule) -> epochs of minibatches -> ClipPPOLoss ->
clipped gradients -> the two Adam optimisers. Statistics come back by name, averaged over the minibatches.

Minibatches are index slices of the flattened batch (a fresh ``torch.randperm`` per epoch) rather than a TorchRL
``ReplayBuffer`` with ``SamplerWithoutReplacement``: the same sampling, but the buffer draws its permutation
differently (every trajectory since the first release would change) and copies the batch into its storage; one
fast-preset update's sampling took 15-18 ms our way against 25-33 ms through the buffer on a 2-core host
(``tools/bench_minibatch.py``, same run, interleaved; retired: ``git show 37bcb59:tools/bench_minibatch.py``)
-- small beside the update, so the reason is the first.

A stateful actor (``model.memory`` other than none) is trained over sequences instead of frames: the
``[num_envs, T]`` batch (its returns computed on it) is cut into ``[num_envs * T / L, L]`` chunks of
``algorithm.chunk_length`` = L consecutive decisions of one env, each starting from the carried state the
collector stored at its first decision; epochs shuffle chunks, minibatches hold ``minibatch_size / L`` of them,
and ClipPPOLoss reads each ``[M, L]`` minibatch in recurrent mode (truncated back-propagation through time).
"""

from __future__ import annotations

import torch
from torchrl.modules import set_recurrent_mode

from uav_snn_rl.models import SpikingMemoryModule
from uav_snn_rl.training.symmetry import with_mirrored_copies

# what the loss reads of a batch whose advantages and returns are computed (and so what a mirrored copy keeps)
LOSS_KEYS = ("observation", "action", "action_log_prob", "advantage", "value_target")
# the per-minibatch statistics (their mean over an update is what gets logged)
STAT_KEYS = (
    "loss/objective",
    "loss/critic",
    "loss/entropy",
    "train/approx_kl",
    "train/clipfrac",
    "train/explained_variance",
    "train/entropy",
    "train/grad_norm_actor",
    "train/grad_norm_critic",
    "train/approx_kl_k3",
)


def is_stateful(actor) -> bool:
    """Whether ``actor`` carries a state across decisions (``model.memory`` other than none)."""
    return any(isinstance(m, SpikingMemoryModule) for m in actor.modules())


def clip_grad_norm(parameters, max_norm: float) -> torch.Tensor:
    """``torch.nn.utils.clip_grad_norm_`` (2-norm) with the same ops in the same order, so the same bits, without
    its per-call grouping of the gradients by device and dtype (one group here): the paper protocol clips
    twice per pass over ~45 samples, where that bookkeeping cost about as much as the arithmetic. Other
    layouts (several devices or dtypes) go to torch's own."""
    params = list(parameters)
    grads = [q.grad for q in params if q.grad is not None]
    if not grads or len({(g.device, g.dtype) for g in grads}) > 1 or grads[0].device.type not in ("cpu", "cuda"):
        return torch.nn.utils.clip_grad_norm_(params, max_norm)
    with torch.no_grad():
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)
        torch._foreach_mul_(grads, torch.clamp(float(max_norm) / (total + 1e-6), max=1.0))
    return total


class PPOUpdate:
    """``update(batch, progress) -> dict of named statistics`` for the agent's loss and optimisers.

    ``progress`` is the fraction of the run's budget already used (the linear lr schedule reads it).
    """

    def __init__(self, parts, algorithm, mirrors=(), anchor: float = 0.0):
        self.parts, self.algorithm = parts, algorithm
        self.mirrors = list(mirrors)  # symmetry copies of each batch (training/symmetry.py; algorithm.mirror)
        if anchor > 0 and self.mirrors:
            raise ValueError("an imitation anchor takes no mirrored copies (their teacher labels are not mirrored)")
        # imitation.anchor: the actor's loss also carries anchor x the negative log-likelihood of the teacher's
        # action, which the collecting policy wrote beside each state (training/imitation.py:with_teacher_labels)
        self.anchor = anchor
        self.stat_keys = STAT_KEYS + (("loss/imitation",) if anchor > 0 else ())
        self._max_std = parts.agent.head.max_std  # the model's std cap, where a std schedule starts
        self.train_actor = True  # False: the update's steps move the critic only (a critic warm-up)
        # model.memory: decisions per chunk (0: a whole batch row); None: frames, the memoryless path
        self.chunk_length = int(getattr(algorithm, "chunk_length", 0)) if is_stateful(parts.actor) else None
        if self.chunk_length is not None and self.mirrors:
            raise ValueError("a stateful actor takes no mirrored copies (a mirrored copy has no carried state)")

    def schedule_exploration(self, progress: float) -> None:
        """With ``final_max_std`` > 0, the policy's std cap at ``progress`` (linear from the model's cap). The
        trainer calls it before each collection, so the policy that flies a batch and the update on it share
        one cap, and a resumed run sets the same cap as the uninterrupted one."""
        if self.algorithm.final_max_std > 0:
            end = self.algorithm.final_max_std
            self.parts.agent.head.max_std = self._max_std + (end - self._max_std) * min(max(progress, 0.0), 1.0)

    def __call__(self, batch, progress: float) -> dict:
        parts, algorithm = self.parts, self.algorithm
        if algorithm.reward_scale != 1.0:  # returns, advantages and the critic's targets in scaled units
            batch.set(("next", "reward"), batch.get(("next", "reward")) * algorithm.reward_scale)
        parts.returns(batch)
        if self.chunk_length is not None:
            return self._update(self.chunks(batch), batch, progress)
        flat = batch.reshape(-1)
        if "mc_valid" in flat.keys():
            flat = flat[flat.get("mc_valid")]
        if flat.shape[0] < algorithm.min_update_steps:  # e.g. batch_cut=drop left nothing complete
            return {}
        collected = flat
        flat = with_mirrored_copies(flat, self.mirrors, LOSS_KEYS)
        return self._update(flat, collected, progress)

    def chunks(self, batch):
        """``[num_envs, T]`` -> ``[num_envs * T / L, L]``: each row cut into consecutive chunks of L decisions."""
        if "mc_valid" in batch.keys():
            raise ValueError("algorithm.batch_cut=drop cannot train a stateful actor (chunks cannot drop frames)")
        length = self.chunk_length or batch.shape[-1]
        if batch.shape[-1] % length:
            raise ValueError(f"algorithm.chunk_length={length} does not divide the batch's {batch.shape[-1]} steps")
        return batch.reshape(-1, length)

    def _update(self, flat, collected, progress: float) -> dict:
        """The epochs over ``flat`` (frames ``[N]``, or chunks ``[N, L]``); ``collected``: the batch flown."""
        parts, algorithm = self.parts, self.algorithm
        if self.anchor > 0 and "teacher_action" not in flat.keys():
            raise KeyError("imitation.anchor > 0 needs the batch's teacher labels: collect with with_teacher_labels")
        n = flat.shape[0]
        if algorithm.lr_schedule == "linear":
            self._set_lr_scale(max(0.0, 1.0 - progress))
        stats, epochs_run = self._epochs(flat, n)
        # one [minibatches, keys] stack, averaged per key (the arithmetic the logged figures have always had)
        means = dict(
            zip(
                self.stat_keys,
                torch.stack([torch.stack([s[k] for k in self.stat_keys]) for s in stats]).mean(0).tolist(),
            )
        )
        # the policy's exploration noise over the batch (std of the raw action, as sampled)
        action_std = float(collected.get("scale").mean()) if "scale" in collected.keys() else float("nan")
        return {
            "train/lr_actor": parts.opt_actor.param_groups[0]["lr"],
            "train/epochs": epochs_run,
            "train/action_std": action_std,
            **means,
        }

    def _epochs(self, flat, n: int) -> tuple[list[dict], int]:
        algorithm = self.algorithm
        size = algorithm.minibatch_size if flat.ndim == 1 else algorithm.minibatch_size // flat.shape[-1]  # chunks
        mb = size if 0 < size < n else n
        per_epoch = len(range(0, n - mb + 1, mb))  # minibatches per epoch
        stats: list[dict] = []
        epochs_run = 0
        actor_stopped = False
        for _ in range(algorithm.epochs):
            if (
                not actor_stopped
                and algorithm.target_kl > 0
                and stats
                and self._last_epoch_kl(stats, per_epoch) > algorithm.target_kl
            ):
                if not algorithm.critic_after_kl_stop:
                    break  # that epoch moved the policy too far from the one that collected the batch
                actor_stopped = True  # the policy stays; the critic goes on fitting this batch's returns
            epochs_run += not actor_stopped
            order = torch.randperm(n) if mb < n else torch.arange(n)
            for start in range(0, n - mb + 1, mb):
                minibatch = flat[order[start : start + mb]]
                if actor_stopped:
                    self._critic_step(minibatch)
                else:
                    stats.append(self._step(minibatch))
        return stats, epochs_run

    def _critic_step(self, minibatch) -> None:
        """One gradient step of the critic alone (its squared error, as in :meth:`_step`)."""
        parts, algorithm = self.parts, self.algorithm
        loss = parts.loss.loss_critic(minibatch)[0].mean()
        parts.opt_critic.zero_grad(set_to_none=True)
        loss.backward()
        clip_grad_norm(parts.critic.parameters(), algorithm.max_grad_norm)
        parts.opt_critic.step()

    @staticmethod
    def _last_epoch_kl(stats: list[dict], per_epoch: int) -> float:
        # k3 = mean(r - 1 - log r) >= 0 (CleanRL's approx_kl) of the last epoch's minibatches
        return float(torch.stack([x["train/approx_kl_k3"] for x in stats[-per_epoch:]]).mean())

    def _step(self, minibatch) -> dict:
        """One gradient step on one minibatch; returns its statistics by name (:data:`STAT_KEYS`)."""
        parts, algorithm = self.parts, self.algorithm
        out = parts.loss(minibatch)
        total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
        extra = {}
        if self.anchor > 0:
            if self.chunk_length is None:
                dist = parts.actor.get_dist(minibatch.select("observation"))
            else:  # a stateful actor reads its [M, L] chunks in recurrent mode, as the loss does
                with set_recurrent_mode(True):
                    dist = parts.actor.get_dist(minibatch.select(*parts.actor.in_keys))
            extra["loss/imitation"] = -dist.log_prob(minibatch.get("teacher_action")).mean()
            total = total + self.anchor * extra["loss/imitation"]
        # k3 from the loss's mean ratio and k1 = -mean(log r)
        kl_k3 = out["mean_ratio"] - 1 + out["kl_approx"]
        if algorithm.lr_schedule == "adaptive":
            self._steer_lr(float(kl_k3))
        parts.opt_actor.zero_grad(set_to_none=True)
        parts.opt_critic.zero_grad(set_to_none=True)
        total.backward()
        gn_a = clip_grad_norm(parts.actor.parameters(), algorithm.max_grad_norm)
        gn_c = clip_grad_norm(parts.critic.parameters(), algorithm.max_grad_norm)
        if self.train_actor:
            parts.opt_actor.step()
        parts.opt_critic.step()
        zero = torch.zeros((), device=out["loss_objective"].device)
        ev = out["explained_variance"].detach()  # chunks [M, L]: TorchRL's per position, so their mean
        ev = ev.reshape(()) if self.chunk_length is None else ev.mean()
        return {
            "loss/objective": out["loss_objective"].detach(),
            "loss/critic": out["loss_critic"].detach(),
            "loss/entropy": out.get("loss_entropy", zero).detach(),
            "train/approx_kl": out["kl_approx"].detach(),
            "train/clipfrac": out["clip_fraction"].detach(),
            "train/explained_variance": ev,
            "train/entropy": out["entropy"].detach() if "entropy" in out.keys() else zero,
            "train/grad_norm_actor": gn_a.detach(),
            "train/grad_norm_critic": gn_c.detach(),
            "train/approx_kl_k3": kl_k3.detach(),
            **{k: v.detach() for k, v in extra.items()},
        }

    def _steer_lr(self, kl: float) -> None:
        """rl_games' adaptive schedule: this minibatch's k3 KL (policy before this step vs the one that
        collected the batch) above 2x ``kl_target`` divides both lrs by 1.5 (down to 1% of the set lr); below
        half of it multiplies them by 1.5 (up to the set lr). The lr lives in the optimisers, so it resumes."""
        algorithm = self.algorithm
        scale = self.parts.opt_actor.param_groups[0]["lr"] / algorithm.actor_lr
        if kl > 2 * algorithm.kl_target:
            scale = max(scale / 1.5, 0.01)
        elif kl < algorithm.kl_target / 2:
            scale = min(scale * 1.5, 1.0)
        self._set_lr_scale(scale)

    def _set_lr_scale(self, scale: float) -> None:
        for opt, lr in (
            (self.parts.opt_actor, self.algorithm.actor_lr),
            (self.parts.opt_critic, self.algorithm.critic_lr),
        ):
            for group in opt.param_groups:
                group["lr"] = lr * scale
