"""DAgger from the layout planner before PPO (training/imitation.py, ``imitation.*``)."""

from __future__ import annotations

import pytest
import torch

QUIET = ("train.progress=false", "train.report=false", "train.video=0", "logger=none")


# a small batched run on `offsets`: 16 envs, 256 frames per update, 12 imitation steps per round
SMALL = (
    "experiment=fast",
    "task=offsets",
    "collector.num_envs=16",
    "collector.frames_per_batch=256",
    "algorithm.minibatch_size=128",
    "imitation.steps=12",
    "imitation.epochs=2",
    "imitation.minibatch_size=64",
    *QUIET,
)
# with two rounds of imitation, one critic warm-up update and an evaluation after every update
IMITATED = (
    *SMALL,
    "imitation.rounds=2",
    "imitation.critic_warmup=1",
    "train.eval_every=1",
    "train.eval_episodes=8",
    "train.final_eval=false",
)


def _small(compose, *extra):
    return compose(*SMALL, *extra)


def test_round_zero_flies_the_planner_and_labels_each_state_with_its_raw_action(compose, tmp_path):
    """The labels are atanh(a / b) of the planner's action in the state the student observed, and round 0's
    states are the planner's own flight: the same env seed flown by the planner gives the same states."""
    from uav_snn_rl.envs import make_env
    from uav_snn_rl.evaluation.baselines import LayoutPlanner
    from uav_snn_rl.training.imitation import PlannerImitation
    from uav_snn_rl.training.trainer import build

    cfg = _small(compose)
    parts = build(cfg)
    dagger = PlannerImitation(parts, 1, 12, 1, 64, 1e-3, 10_000)
    obs, labels, _ = dagger.fly(teacher_acts=True)
    env = make_env(num_envs=16, seed=cfg.seed, task="offsets", params=parts.env.base_env.params)
    planner = LayoutPlanner(env.base_env)
    td = env.reset()
    bound = env.base_env.params.action_bound
    for t in range(12):
        a = planner(td["state"])
        expected = torch.atanh((a / bound).clamp(-0.999, 0.999))
        torch.testing.assert_close(labels[t * 16 : (t + 1) * 16], expected)
        torch.testing.assert_close(obs[t * 16 : (t + 1) * 16], td["observation"])
        td["action"] = expected
        _, td = env.step_and_maybe_reset(td)


def test_the_fit_raises_the_likelihood_of_the_labels(compose):
    from uav_snn_rl.training.imitation import PlannerImitation
    from uav_snn_rl.training.trainer import build

    torch.manual_seed(0)
    parts = build(_small(compose, "model=ann"))
    dagger = PlannerImitation(parts, 1, 12, 1, 64, 1e-3, 10_000)
    obs, labels, _ = dagger.fly(teacher_acts=True)
    first = dagger.fit(obs, labels)
    dagger.epochs = 30
    assert dagger.fit(obs, labels) < first - 1.0


def test_imitation_runs_before_ppo_counts_its_frames_and_is_not_repeated_on_resume(compose, tmp_path):
    """The run's budget and eval_history.csv include the imitation (its evaluation at update 0); the first
    imitation.critic_warmup updates leave the actor as imitation left it; a resumed run goes straight on."""
    from uav_snn_rl.runfiles import read_eval_history
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose(*IMITATED, "train.max_frames=1024")
    trainer = Trainer(cfg, tmp_path)
    seen = []  # per PPO update: did the actor move
    update = trainer.update

    def spy(batch):
        before = [p.detach().clone() for p in trainer.parts.actor.parameters()]
        out = update(batch)
        seen.append(not all(torch.equal(a, b) for a, b in zip(before, trainer.parts.actor.parameters())))
        return out

    trainer.update = spy
    trainer.run()
    assert seen[0] is False and all(seen[1:]) and len(seen) >= 2
    history = read_eval_history(tmp_path)
    assert history[0]["updates"] == 0 and history[0]["frames"] == 2 * 12 * 16  # 2 rounds x 12 steps x 16 envs
    assert trainer.frames >= 1024 and trainer.updates == (1024 - 384) // 256 + 1

    resumed = Trainer(compose(*IMITATED, "resume=true", "train.max_frames=1536"), tmp_path)
    frames = resumed.frames
    resumed.imitate = lambda *a: pytest.fail("a resumed run imitated again")
    resumed.run()
    assert resumed.frames > frames


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["imitation.rounds=-1"], r"^imitation\.rounds=-1 is invalid: must be >= 0"),
        (["imitation.steps=0"], r"^imitation\.steps=0 is invalid: must be >= 1"),
        (["imitation.lr=0"], r"^imitation\.lr=0\.0 is invalid: must be > 0"),
        (["imitation.anchor=-1"], r"^imitation\.anchor=-1\.0 is invalid: must be >= 0"),
        (
            ["imitation.anchor=1", "algorithm.mirror=y"],
            r"^imitation\.anchor=1\.0 is invalid: must be 0 with algorithm\.mirror",
        ),
        (
            ["imitation.anchor=1", "collector=episode"],
            r"^imitation\.anchor=1\.0 is invalid: must be 0 with collector\.kind=",
        ),
    ],
)
def test_bad_imitation_values_are_refused_with_their_key(compose, overrides, needle):
    from uav_snn_rl.training.config import ConfigError, validate

    with pytest.raises(ConfigError, match=needle):
        validate(compose("experiment=fast", "task=offsets", *overrides))


def test_imitation_on_the_paper_task_is_refused(compose):
    from uav_snn_rl.envs import make_env
    from uav_snn_rl.training.config import ConfigError, validate
    from uav_snn_rl.training.imitation import teacher_of

    with pytest.raises(ConfigError, match=r"^imitation\.rounds=2 is invalid: must be 0 with task=paper"):
        validate(compose("imitation.rounds=2"))
    with pytest.raises(ValueError, match=r"^imitation needs a level of the task family"):
        teacher_of(make_env(num_envs=1).base_env)
    with pytest.raises(ConfigError, match=r"^imitation\.anchor=0\.5 is invalid: must be 0 with task=paper"):
        validate(compose("imitation.anchor=0.5"))


def test_the_quadrotor_imitates_its_reference_on_the_paper_track_too(compose):
    """Its reference controller flies any track, so the paper layout has a teacher with body=quadrotor."""
    from uav_snn_rl.envs import make_env
    from uav_snn_rl.evaluation.baselines import QuadrotorPlanner
    from uav_snn_rl.training.config import validate
    from uav_snn_rl.training.imitation import teacher_of

    validate(compose("experiment=fast", "body=quadrotor", "imitation.rounds=2", "imitation.anchor=0.5"))
    env = make_env(num_envs=4, seed=1, body="quadrotor")
    td = env.reset()
    u = teacher_of(env.base_env)(td["state"])
    assert u.shape == (4, 4) and torch.isfinite(u).all()  # the quadrotor's command is normalised: bound 1
    torch.testing.assert_close(torch.tanh(u), QuadrotorPlanner(env.base_env)(td["state"]).clamp(-0.999, 0.999))


def _teacher_nll(parts, obs, labels) -> float:
    from tensordict import TensorDict

    with torch.no_grad():
        dist = parts.actor.get_dist(TensorDict({"observation": obs}, batch_size=[obs.shape[0]]))
        return float(-dist.log_prob(labels).mean())


def test_the_anchor_keeps_ppo_near_the_teacher(compose, tmp_path):
    """With imitation.anchor the PPO updates also fit the teacher's labels of the batch's own states: from the
    same imitated start and seed, the anchored run ends nearer the teacher than the plain one, and logs it."""
    from uav_snn_rl.training.imitation import PlannerImitation
    from uav_snn_rl.training.trainer import Trainer, seed_everything

    nll, logged = {}, {}
    for anchor in (0.0, 5.0):
        cfg = compose(
            *IMITATED,
            "model=ann",
            "imitation.critic_warmup=0",
            "train.max_frames=2048",
            "train.eval_every=0",
            f"imitation.anchor={anchor}",
        )
        trainer = Trainer(cfg, tmp_path / str(anchor))
        update = trainer.update

        def spy(batch, update=update, anchor=anchor):
            out = update(batch)
            logged.setdefault(anchor, []).append(out)
            return out

        trainer.update = spy
        trainer.run()
        seed_everything(123)  # the same probe states for both runs: the teacher's own flight
        probe = PlannerImitation(trainer.parts, 1, 12, 1, 64, 1e-3, 10_000)
        nll[anchor] = _teacher_nll(trainer.parts, *probe.fly(teacher_acts=True)[:2])
    assert "loss/imitation" in logged[5.0][0] and "loss/imitation" not in logged[0.0][0]
    assert nll[5.0] < nll[0.0] - 0.1


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["fast", "quadrotor"])  # the point mass, the quadrotor
def test_the_imitated_snn_flies_held_out_offsets_layouts(compose, preset):
    """Issues 26 and 28: four rounds of DAgger (102k frames) and no PPO: the SNN flies >= 95% of 500 held-out
    episodes of `offsets`, on the point mass from its layout planner (which flies 100%; PPO alone 79-87% at 1M
    frames) and on the quadrotor from its reference controller (100%; PPO alone 35-46%), docs/results.md."""
    from uav_snn_rl.evaluation import evaluate
    from uav_snn_rl.training.imitation import PlannerImitation
    from uav_snn_rl.training.trainer import build, seed_everything

    seed_everything(0)
    cfg = compose(f"experiment={preset}", "task=offsets", *QUIET)
    parts = build(cfg)
    PlannerImitation(parts, 4, 100, 10, 4096, 1e-3, 400_000).run()
    out = evaluate(
        "learned", parts.spec.evaluation("heldout"), episodes=500, seed=20_000, actor=parts.actor, trajectories=0
    )
    assert out["success_rate"] >= 0.95
