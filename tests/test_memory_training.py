"""Training a stateful spiking actor (``model.memory``, docs/memory.md "Training with memory"): collection
carries the state, the PPO update runs over chunks from their stored states, imitation and evaluation carry it
too, and ``model.memory=none`` keeps its frame-by-frame path."""

from __future__ import annotations

import json
import re

import pytest
import torch
from torchrl.envs import InitTracker
from torchrl.modules import set_recurrent_mode

QUIET = ("train.progress=false", "train.report=false", "train.video=0", "logger=none")
# 16 envs x 16 steps per batch, chunks of 8 decisions, minibatches of 8 chunks
SMALL = (
    "experiment=fast",
    "model.memory=membrane",
    "collector.num_envs=16",
    "collector.frames_per_batch=256",
    "algorithm.minibatch_size=64",
    "algorithm.chunk_length=8",
    *QUIET,
)


def _collect(cfg):
    from uav_snn_rl.training.collectors import VectorCollector
    from uav_snn_rl.training.trainer import build, seed_everything

    seed_everything(cfg.seed)
    parts = build(cfg)
    collector = VectorCollector(parts.env, parts.actor, cfg.collector.frames_per_batch)
    batch = collector.collect_one()
    collector.shutdown()
    return parts, batch


def test_collection_carries_the_state_and_resets_it_at_episode_starts(compose):
    """Each decision's stored state is the one the previous decision of its env handed on, and zero where an
    episode starts (``is_init``)."""
    _, batch = _collect(compose(*SMALL))
    assert batch.shape == (16, 16)
    for name in ("mem1", "mem2", "mem_head"):
        now = batch["recurrent_state", name]
        handed = batch["next", "recurrent_state", name]
        init = batch["is_init"].squeeze(-1)
        torch.testing.assert_close(now[:, 1:][~init[:, 1:]], handed[:, :-1][~init[:, 1:]], rtol=0, atol=0)
        assert bool(init[:, 0].all())  # the first batch starts every env
        assert float(now[init].abs().max()) == 0.0 if bool(init.any()) else True
    assert bool((batch["recurrent_state", "mem1"][:, 1:].abs().sum(-1) > 0).any())  # something is carried


def test_chunks_start_from_their_stored_state_and_the_loss_sees_ratio_one(compose):
    """The update's ``[num_envs * T / L, L]`` chunks, run in recurrent mode from each chunk's stored state, give
    the log-probs the collector recorded step by step: ClipPPOLoss's ratio is 1 before any step."""
    from uav_snn_rl.training.ppo import PPOUpdate

    cfg = compose(*SMALL)
    parts, batch = _collect(cfg)
    ppo = PPOUpdate(parts, cfg.algorithm)
    assert ppo.chunk_length == 8
    parts.returns(batch)
    chunks = ppo.chunks(batch)
    assert chunks.shape == (32, 8)
    torch.testing.assert_close(chunks[1]["observation"], batch[0, 8:16]["observation"], rtol=0, atol=0)
    with torch.no_grad(), set_recurrent_mode(True):
        dist = parts.actor.get_dist(chunks.select(*parts.actor.in_keys))
    torch.testing.assert_close(dist.log_prob(chunks["action"]), chunks["action_log_prob"], rtol=1e-5, atol=1e-5)
    out = parts.loss(chunks[:8].clone())
    assert abs(float(out["mean_ratio"]) - 1.0) < 1e-5
    assert abs(float(out["kl_approx"])) < 1e-5
    assert float(out["clip_fraction"]) == 0.0


def test_the_update_runs_over_chunks_and_moves_the_actor(compose):
    from uav_snn_rl.training.ppo import PPOUpdate

    cfg = compose(*SMALL, "algorithm.epochs=1")
    parts, batch = _collect(cfg)
    ppo = PPOUpdate(parts, cfg.algorithm)
    seen = []
    step = ppo._step
    ppo._step = lambda mb: (seen.append(tuple(mb.shape)), step(mb))[1]
    before = [p.detach().clone() for p in parts.actor.parameters()]
    stats = ppo(batch, 0.0)
    assert seen == [(8, 8)] * 4  # 32 chunks of 8, minibatches of 64 / 8 chunks
    assert abs(stats["train/approx_kl"]) < 1.0
    assert any(not torch.equal(a, p) for a, p in zip(before, parts.actor.parameters()))


def test_memory_none_keeps_the_frame_path(compose):
    """No memory transforms on the env, frame minibatches, the episode collector's lean loop, and
    ``algorithm.chunk_length`` ignored (not validated)."""
    from uav_snn_rl.training.collectors import EpisodeCollector
    from uav_snn_rl.training.config import validate
    from uav_snn_rl.training.ppo import PPOUpdate
    from uav_snn_rl.training.trainer import build

    cfg = compose("experiment=fast", "collector.num_envs=16", "collector.frames_per_batch=256", *QUIET)
    parts = build(cfg)
    assert not any(isinstance(t, InitTracker) for t in parts.env.transform)
    assert PPOUpdate(parts, cfg.algorithm).chunk_length is None
    validate(compose("experiment=fast", "algorithm.chunk_length=7", *QUIET))
    paper = compose(*QUIET)
    p = build(paper)
    assert EpisodeCollector(p.env, p.actor).lean


def test_episode_collector_flies_a_stateful_actor_by_rollout(compose):
    """The paper protocol with memory: the lean loop steps aside (it has no state), env.rollout carries it,
    and the update takes the episode as one chunk."""
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose(
        "model.memory=membrane", "algorithm.chunk_length=0", "train.episodes=2", "train.final_eval=false", *QUIET
    )
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        trainer = Trainer(cfg, d)
        assert trainer.ppo.chunk_length == 0  # algorithm.chunk_length (16) is not used: the episode is the chunk
        collector = trainer.make_collector()
        assert not collector.lean
        batch = collector.collect_one()
        assert batch.shape[0] == 1 and "recurrent_state" in batch.keys()
        assert trainer.update(batch)


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (
            ["algorithm.chunk_length=5"],
            "algorithm.chunk_length=5 is invalid: must be 0 or a divisor of the collector's",
        ),
        (["algorithm.chunk_length=-1"], "algorithm.chunk_length=-1 is invalid: must be >= 0"),
        (["algorithm.minibatch_size=60"], "algorithm.minibatch_size=60 is invalid: must be a multiple of the chunk"),
        (["algorithm.batch_cut=drop"], "algorithm.batch_cut='drop' is invalid: must be bootstrap with model.memory"),
        (["algorithm.mirror=y"], "algorithm.mirror='y' is invalid: must be none with model.memory"),
        (["model.memory=gru"], "model.memory='gru' is invalid: must be one of none, membrane, recurrent, adaptive"),
        (["model=ann"], "model.memory='membrane' is invalid: must be none with model.name=ann"),
    ],
)
def test_refusals(compose, overrides, needle):
    from uav_snn_rl.training.config import ConfigError, validate

    with pytest.raises(ConfigError, match=re.escape(needle)):
        validate(compose(*SMALL, *overrides))


def test_episode_collector_with_memory_takes_the_whole_batch(compose):
    from uav_snn_rl.training.config import ConfigError, validate

    validate(compose("model.memory=membrane", *QUIET))  # the paper protocol: chunk_length not used
    with pytest.raises(ConfigError, match=re.escape("algorithm.minibatch_size=8 is invalid: must be 0 with collector")):
        validate(compose("model.memory=membrane", "algorithm.minibatch_size=8", *QUIET))


def test_imitation_flies_the_student_with_its_state_and_fits_chunks(compose):
    from uav_snn_rl.training.imitation import PlannerImitation
    from uav_snn_rl.training.trainer import build

    cfg = compose(*SMALL, "task=offsets")
    parts = build(cfg)
    dagger = PlannerImitation(parts, 2, 12, 2, 64, 1e-3, 10_000, chunk_length=8)
    flight, _ = dagger.fly_sequences(teacher_acts=True)
    assert flight.shape == (16, 12) and "teacher_action" in flight.keys()
    chunks = dagger.chunks(flight)
    assert chunks.shape == (16, 8)  # 12 steps: one whole chunk of 8 per env, the last 4 left out
    assert bool((flight["recurrent_state", "mem1"][:, 1:].abs().sum(-1) > 0).any())
    first = dagger.fit_sequences(chunks)
    out = dagger.run()
    assert out["frames"] == 2 * 16 * 12 and first == first


def test_end_to_end_membrane_run_writes_its_checkpoint_and_evaluation(compose, tmp_path):
    """``experiment=fast model.memory=membrane``, two updates: the checkpoint loads a stateful actor, the
    periodic and final evaluations carry its state (spike counts from its per-layer counts)."""
    from uav_snn_rl.policy import load_actor
    from uav_snn_rl.training.ppo import is_stateful
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose(*SMALL, "train.max_frames=512", "train.eval_every=1", "train.eval_episodes=16")
    summary = Trainer(cfg, tmp_path).run()
    assert summary["frames"] == 512
    rows = (tmp_path / "eval_history.csv").read_text().strip().splitlines()
    assert len(rows) == 3  # header + one evaluation per update
    results = json.loads((tmp_path / "eval.json").read_text())
    assert results["episodes"] == 16 and results["spikes"]["layer1"]["spikes_per_decision"] > 0
    actor, _, _ = load_actor(str(tmp_path / "checkpoints" / "final.pt"))
    assert is_stateful(actor)


def test_evaluation_resets_the_state_at_episode_starts(compose):
    """An evaluation of a stateful actor is the same whatever state its env held before: reset zeroes it."""
    from uav_snn_rl.envs import EnvSpec
    from uav_snn_rl.evaluation.evaluate import evaluate
    from uav_snn_rl.models import make_actor

    torch.manual_seed(0)
    actor = make_actor({"memory": "membrane"})
    spec = EnvSpec()
    a = evaluate("learned", spec, episodes=8, seed=3, actor=actor, trajectories=0)
    b = evaluate("learned", spec, episodes=8, seed=3, actor=actor, trajectories=0)
    assert a["mean_reward"] == b["mean_reward"] and a["spikes"]["decisions"] == b["spikes"]["decisions"]
    assert a["spikes"]["decisions"] > 8
