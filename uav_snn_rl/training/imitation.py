"""Imitation of the layout planner before PPO (issue 26): DAgger with a privileged teacher.

Why: on the task family's levels the PPO policies never brake -- they cross every plane at the speed limit --
so they miss the layouts whose openings ask for a sharp lateral move, on the training ranges as much as on the
held-out ones (docs/results.md, "Generalisation"). The layout planner slows down exactly there and flies every
layout. DAgger (Ross, Gordon and Bagnell 2011) with a teacher that reads the true state and layout is how
learned agile flight starts from an expert ("learning by cheating", Chen et al. 2019; Kaufmann et al. 2020;
Loquercio et al. 2021): the student flies, the teacher labels every state it visits, the student is fitted to
all the labels so far, and it flies again. The student sees only its own observation.

Round 0 flies the teacher's actions (plain behaviour cloning on the teacher's states), later rounds the
student's own samples. The fit maximises the log-likelihood of the teacher's raw action ``u = atanh(a / b)``
under the student's Normal, so mean and std are both fitted (the std ends near the student's error). Every
layout is drawn from the training env, i.e. from the training ranges. Then PPO goes on from the fitted actor;
``imitation.critic_warmup`` updates train the critic alone first, so a critic that knows nothing yet does not
move a policy that already flies.

A stateful student (``model.memory`` other than none) flies carrying its state (the env has the actor's
``memory_transforms``), and is fitted over sequences: each round's ``[num_envs, steps]`` flight is cut into
chunks of ``algorithm.chunk_length`` decisions (0: the whole round; the last ``steps mod L`` decisions of each
row are left out of the fit), each starting from the state the student carried at its first decision, and the
fit runs the student over ``[M, L]`` minibatches of chunks in recurrent mode. The stored states are those of
the student that flew (a round older than the one being fitted), as a PPO batch's are.
"""

from __future__ import annotations

import time

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule, TensorDictSequential, set_interaction_type
from torchrl.modules import set_recurrent_mode

from uav_snn_rl.envs import dynamics
from uav_snn_rl.envs.bodies import action_bound_of, reference_controller
from uav_snn_rl.training.ppo import is_stateful

_EDGE = 1.0 - 1e-3  # a saturated teacher action (|a| = b) becomes u = atanh(0.999) = 3.8, not infinity


def teacher_of(base_env):
    """The raw action ``u`` the planner of ``base_env``'s body would take in the env's current state."""
    if base_env.task is None and base_env.body == dynamics.POINT_MASS:
        raise ValueError("imitation needs a level of the task family (the planner reads its layout), not task=paper")
    planner = reference_controller(base_env)
    bound = action_bound_of(base_env.body, base_env.params)

    def teacher(state: torch.Tensor) -> torch.Tensor:
        return torch.atanh((planner(state) / bound).clamp(-_EDGE, _EDGE))

    return teacher


def with_teacher_labels(actor, teacher) -> TensorDictSequential:
    """``actor``, then ``teacher`` on the same step's ``"state"`` into ``"teacher_action"``: the collecting
    policy of ``imitation.anchor``. The teacher reads the env's current layout, wind and delay, so it labels a
    state only while that state is flown, never afterwards from a batch."""
    return TensorDictSequential(actor, TensorDictModule(teacher, in_keys=["state"], out_keys=["teacher_action"]))


class PlannerImitation:
    """``rounds`` of DAgger on ``parts`` (the trainer's env and actor): fly ``steps`` env steps (every row of
    the batched env), label, fit ``epochs`` passes over the labels so far (at most ``keep`` of them, the
    newest) in minibatches of ``minibatch_size`` with Adam at ``lr``. A stateful actor: over chunks of
    ``chunk_length`` decisions (0: a whole round), ``minibatch_size / chunk_length`` chunks per step."""

    def __init__(
        self,
        parts,
        rounds: int,
        steps: int,
        epochs: int,
        minibatch_size: int,
        lr: float,
        keep: int,
        chunk_length: int = 0,
    ):
        self.parts, self.rounds, self.steps, self.epochs = parts, rounds, steps, epochs
        self.minibatch_size, self.keep = minibatch_size, keep
        self.stateful = is_stateful(parts.actor)
        self.chunk_length = min(chunk_length or steps, steps)
        self.optimizer = torch.optim.Adam(parts.actor.parameters(), lr=lr)
        self.teacher = teacher_of(parts.env.base_env)

    @torch.no_grad()
    def fly(self, teacher_acts: bool) -> tuple[torch.Tensor, torch.Tensor, int]:
        """(observations, teacher labels, finished episodes) of ``steps`` steps of every row."""
        env, actor = self.parts.env, self.parts.actor
        td = env.reset()
        obs, labels, ended = [], [], 0
        for _ in range(self.steps):
            label = self.teacher(td["state"])
            with set_interaction_type(InteractionType.RANDOM):
                td = actor(td)
            if teacher_acts:
                td["action"] = label
            obs.append(td["observation"].clone())
            labels.append(label)
            out, td = env.step_and_maybe_reset(td)
            ended += int(out["next", "done"].sum())
        return torch.cat(obs), torch.cat(labels), ended

    @torch.no_grad()
    def fly_sequences(self, teacher_acts: bool) -> tuple[TensorDict, int]:
        """A stateful student's flight: ``[num_envs, steps]`` of what it read (observation, carried state,
        ``is_init``) with the teacher's ``"teacher_action"``, and the finished episodes."""
        env, actor = self.parts.env, self.parts.actor
        td = env.reset()
        steps, ended = [], 0
        for _ in range(self.steps):
            label = self.teacher(td["state"])
            step = td.select(*actor.in_keys).clone()
            with set_interaction_type(InteractionType.RANDOM):
                td = actor(td)
            if teacher_acts:
                td["action"] = label
            step["teacher_action"] = label
            steps.append(step)
            out, td = env.step_and_maybe_reset(td)
            ended += int(out["next", "done"].sum())
        return torch.stack(steps, dim=1), ended

    def chunks(self, flight: TensorDict) -> TensorDict:
        """``[num_envs, steps]`` -> ``[num_envs * (steps // L), L]`` chunks of consecutive decisions."""
        length = self.chunk_length
        whole = flight.shape[1] - flight.shape[1] % length
        return flight[:, :whole].reshape(-1, length)

    def fit_sequences(self, data: TensorDict) -> float:
        """:meth:`fit` over ``[C, L]`` chunks (the student in recurrent mode, each chunk from its stored state)."""
        actor, n, length = self.parts.actor, data.shape[0], data.shape[1]
        mb = min(max(self.minibatch_size // length, 1), n)
        last = []
        for _ in range(self.epochs):
            last = []
            order = torch.randperm(n, device=data.device)
            for start in range(0, n - mb + 1, mb):
                chunk = data[order[start : start + mb]]
                with set_recurrent_mode(True):
                    dist = actor.get_dist(chunk.select(*actor.in_keys))
                loss = -dist.log_prob(chunk.get("teacher_action")).mean()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                last.append(loss.detach())
        return float(torch.stack(last).mean())

    def fit(self, obs: torch.Tensor, labels: torch.Tensor) -> float:
        """``epochs`` passes of minibatch Adam on the mean negative log-likelihood; its last pass's mean."""
        actor, n = self.parts.actor, obs.shape[0]
        mb = min(self.minibatch_size, n)
        last = []
        for _ in range(self.epochs):
            last = []
            order = torch.randperm(n, device=obs.device)
            for start in range(0, n - mb + 1, mb):
                rows = order[start : start + mb]
                dist = actor.get_dist(TensorDict({"observation": obs[rows]}, batch_size=[mb]))
                loss = -dist.log_prob(labels[rows]).mean()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                last.append(loss.detach())
        return float(torch.stack(last).mean())

    def run(self, report=None) -> dict:
        """All rounds; ``report(round, stats)`` after each. Returns the frames flown and the seconds spent."""
        if self.stateful:
            return self._run_sequences(report)
        t0, frames = time.perf_counter(), 0
        obs_all = labels_all = None
        for r in range(self.rounds):
            obs, labels, ended = self.fly(teacher_acts=r == 0)
            frames += obs.shape[0]
            obs_all = obs if obs_all is None else torch.cat([obs_all, obs])[-self.keep :]
            labels_all = labels if labels_all is None else torch.cat([labels_all, labels])[-self.keep :]
            nll = self.fit(obs_all, labels_all)
            if report is not None:
                report(r, {"imitation/nll": nll, "imitation/labels": obs_all.shape[0], "imitation/episodes": ended})
        return {"frames": frames, "seconds": time.perf_counter() - t0}

    def _run_sequences(self, report=None) -> dict:
        """:meth:`run` for a stateful student: flights carrying its state, fits over chunks (the newest
        ``keep // L`` chunks kept)."""
        t0, frames, data = time.perf_counter(), 0, None
        for r in range(self.rounds):
            flight, ended = self.fly_sequences(teacher_acts=r == 0)
            frames += flight.numel()
            chunks = self.chunks(flight)
            data = chunks if data is None else torch.cat([data, chunks])
            data = data[-max(self.keep // self.chunk_length, 1) :]
            nll = self.fit_sequences(data)
            if report is not None:
                report(r, {"imitation/nll": nll, "imitation/labels": data.numel(), "imitation/episodes": ended})
        return {"frames": frames, "seconds": time.perf_counter() - t0}
