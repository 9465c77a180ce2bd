"""The trainer end to end: a short paper-protocol run through the Hydra config, outputs and summary."""

import csv
import json
import platform
import re
import sys

import pytest
import torch

from tests.conftest import ROOT, run_cli
from uav_snn_rl.cli.train import run
from uav_snn_rl.runfiles import read_metrics
from uav_snn_rl.training.config import ConfigError, validate
from uav_snn_rl.training.trainer import Trainer

# a fast-preset ANN run of a few 64-frame updates on 4 envs, and a run that writes nothing beyond its logs
TINY_FAST = ("experiment=fast", "model=ann", "collector.num_envs=4", "collector.frames_per_batch=64")
QUIET = ("train.progress=false", "train.report=false", "train.final_eval=false")


def test_default_config_is_the_paper_protocol(compose):
    cfg = compose()
    assert cfg.experiment_name == "paper" and cfg.seed == 7 and cfg.train.episodes == 3000
    assert cfg.collector.kind == "episode" and cfg.collector.num_envs == 1
    assert (cfg.curriculum.start, cfg.curriculum.warmup, cfg.env.window_size) == (60.0, 800, 20.0)
    a = cfg.algorithm
    assert (
        a.gamma,
        a.actor_lr,
        a.critic_lr,
        a.clip_epsilon,
        a.epochs,
        a.entropy_coeff,
        a.critic_coeff,
        a.max_grad_norm,
    ) == (0.99, 3e-4, 1e-3, 0.2, 10, 0.0005, 0.5, 1.0)
    assert (cfg.model.name, cfg.model.num_steps, cfg.model.beta) == ("snn", 20, 0.9)
    assert cfg.logger.name == "wandb" and cfg.logger.mode == "offline"


def test_short_training_run_end_to_end(compose, tmp_path):
    cfg = compose(
        "train.episodes=6",
        "train.checkpoint_every=3",
        "logger=csv",
        "train.progress=false",
        "curriculum.warmup=4",
        "train.video=2",
    )
    summary = run(cfg, str(tmp_path))
    assert (tmp_path / "flights.gif").stat().st_size > 0  # the final evaluation's first 2 flights, animated
    assert "flights.gif" in (tmp_path / "report.md").read_text()
    with open(tmp_path / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    for col in ("episode", "reward", "steps", "windows_passed", "success", "window_size", "event"):
        assert col in rows[0]
    # the curriculum: 60 -> 20 over 4 episodes
    assert [float(r["window_size"]) for r in rows] == pytest.approx([60, 50, 40, 30, 20, 20])
    assert all(r["event"] in ("success", "missed_window", "out_of_bounds", "timeout") for r in rows)
    assert all(1 <= int(r["steps"]) <= 220 for r in rows)
    assert (tmp_path / "checkpoints" / "last.pt").exists() and (tmp_path / "checkpoints" / "final.pt").exists()
    assert summary["episodes"] == 6 and json.loads((tmp_path / "summary.json").read_text())["episodes"] == 6
    # the final deterministic evaluation, as uav-snn-eval writes it
    ev = json.loads((tmp_path / "eval.json").read_text())
    assert ev["episodes"] == 32 and ev["checkpoint"].endswith("final.pt") and "pd" in ev["baselines"]
    assert summary["eval_success_rate"] == ev["success_rate"]
    metrics = (tmp_path / "metrics.csv").read_text()
    for key in (
        "train/reward",
        "train/episode_length",
        "train/approx_kl",
        "train/clipfrac",
        "train/explained_variance",
        "train/action_std",
        "loss/critic",
        "time/update",
    ):
        assert key in metrics


def test_training_changes_the_networks(compose, tmp_path):
    cfg = compose("train.episodes=2", "logger=none", "train.progress=false")
    trainer = Trainer(cfg, tmp_path)
    before = [p.detach().clone() for p in trainer.parts.actor.parameters()]
    trainer.run()
    after = list(trainer.parts.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before))
    assert trainer.parts.opt_actor.param_groups[0]["lr"] == 3e-4
    assert trainer.parts.opt_critic.param_groups[0]["lr"] == 1e-3


def test_same_seed_same_episodes(compose, tmp_path):
    outs = []
    for name in ("a", "b"):
        cfg = compose("train.episodes=3", "logger=none", "train.progress=false", "seed=11")
        run(cfg, str(tmp_path / name))
        rows = (tmp_path / name / "episodes.csv").read_text().splitlines()
        outs.append([",".join(r.split(",")[:-1]) for r in rows])  # all but wall_time
    assert outs[0] == outs[1]


@pytest.mark.parametrize(
    "override,needle",
    [
        ("env.window_size=150", "env.window_size=150.0 is invalid"),
        ("env.dt=0", "env.dt=0.0 is invalid"),
        ("algorithm.gamma=1.5", "algorithm.gamma=1.5 is invalid"),
        ("model.beta=0", "model.beta=0.0 is invalid"),
        ("train.episodes=0", "train.episodes=0 is invalid"),
        ("algorithm.actor_lr=-1", "algorithm.actor_lr=-1.0 is invalid"),
        ("algorithm.lr_schedule=cosine", "algorithm.lr_schedule='cosine' is invalid"),
        ("algorithm.kl_target=0", "algorithm.kl_target=0.0 is invalid"),
        ("model.head_reset=zero", "model.head_reset='zero' is invalid"),
        ("runtime.kernel=gpu", "runtime.kernel='gpu' is invalid: must be one of auto, native, torch"),
        ("model.backend=loihi", "model.backend='loihi' is invalid: must be one of fused, snntorch"),
        ("env.max_steps=0", "env.max_steps=0 is invalid: must be >= 1"),
        ("algorithm.advantage_stats=ema", "algorithm.advantage_stats='ema' is invalid: must be one of batch, running"),
        ("algorithm.advantage_decay=1", "algorithm.advantage_decay=1.0 is invalid: must be in [0, 1)"),
        ("algorithm.final_max_std=2", "algorithm.final_max_std=2.0 is invalid: must be 0 or in [model.min_std"),
    ],
)
def test_bad_values_are_rejected_with_their_key(compose, override, needle):
    with pytest.raises(ConfigError, match=re.escape(needle)):
        validate(compose(override))


def test_std_schedule_caps_the_policy_std_linearly(compose):
    from uav_snn_rl.training.ppo import PPOUpdate
    from uav_snn_rl.training.trainer import build

    cfg = compose("experiment=online")  # the cap falls from model.max_std = 1.0 to algorithm.final_max_std = 0.2
    parts = build(cfg)
    ppo = PPOUpdate(parts, cfg.algorithm)
    obs = torch.randn(64, 6)
    for progress, cap in ((0.0, 1.0), (0.5, 0.6), (1.0, 0.2), (1.5, 0.2)):
        ppo.schedule_exploration(progress)
        assert parts.agent.head.max_std == pytest.approx(cap)
        with torch.no_grad():
            _, scale, _ = parts.agent.head(obs)
        assert float(scale.max()) <= cap + 1e-6
    still = PPOUpdate(parts, compose().algorithm)  # final_max_std = 0 (the paper): the cap is never touched
    parts.agent.head.max_std = 0.7
    still.schedule_exploration(0.5)
    assert parts.agent.head.max_std == 0.7


def test_cli_runs_and_rejects_bad_input_without_traceback(tmp_path):
    ok = run_cli(["train.episodes=2", "logger=none", "train.progress=false", f"hydra.run.dir={tmp_path}/run"], ROOT)
    assert ok.returncode == 0, ok.stderr
    assert "Training summary" in ok.stdout and (tmp_path / "run" / ".hydra" / "config.yaml").exists()
    log = (tmp_path / "run" / "train.log").read_text()  # train.log holds what the run printed
    assert "Training summary" in log and ok.stdout.strip().splitlines()[-1] in log
    bad = run_cli(["env.dt=-1", f"hydra.run.dir={tmp_path}/bad"], ROOT)
    assert bad.returncode == 2 and "env.dt=-1.0 is invalid" in bad.stderr and "Traceback" not in bad.stderr
    assert "env.dt=-1.0 is invalid" in (tmp_path / "bad" / "train.log").read_text()
    typo = run_cli(["algorithm.gama=0.9", f"hydra.run.dir={tmp_path}/typo"], ROOT)
    assert typo.returncode != 0 and "gama" in typo.stderr


def test_fast_preset_end_to_end(compose, tmp_path):
    cfg = compose(
        "experiment=fast",
        "collector.num_envs=8",
        "collector.frames_per_batch=128",
        "algorithm.minibatch_size=64",
        "train.max_frames=256",
        "train.eval_every=1",
        "train.eval_episodes=16",
        "logger=csv",
        "train.progress=false",
        "train.report=false",
    )
    assert cfg.algorithm.advantage == "mc" and cfg.algorithm.batch_cut == "bootstrap"
    assert cfg.curriculum.enabled is False
    summary = run(cfg, str(tmp_path))
    assert summary["frames"] == 256
    history = (tmp_path / "eval_history.csv").read_text().splitlines()
    assert history[0].startswith("updates,frames,train_time_s,success_rate") and len(history) == 3
    assert "eval/success_rate" in (tmp_path / "metrics.csv").read_text()


@pytest.mark.parametrize("variant", ["algorithm.advantage=gae", "algorithm.batch_cut=drop"])
def test_fast_preset_with_gae_and_with_drop(compose, tmp_path, variant):
    cfg = compose(
        *TINY_FAST,
        variant,
        "algorithm.minibatch_size=16",
        "train.max_frames=64",
        "train.eval_every=0",
        "logger=none",
        "train.progress=false",
        "train.report=false",
    )
    assert run(cfg, str(tmp_path))["frames"] == 64


@pytest.mark.slow
def test_ann_fast_preset_learns_the_task(compose, tmp_path):
    """Learning check (minutes): the ANN on the fast preset reaches >= 95% deterministic success."""
    cfg = compose(
        "experiment=fast",
        "model=ann",
        "train.max_frames=196608",
        "train.eval_every=2",
        "logger=none",
        "train.progress=false",
        "train.report=false",
    )
    run(cfg, str(tmp_path))
    rates = [float(line.split(",")[3]) for line in (tmp_path / "eval_history.csv").read_text().splitlines()[1:]]
    assert max(rates) >= 0.95


@pytest.mark.slow
def test_snn_fast_preset_learns_the_task_near_the_thrust_bound(compose, tmp_path):
    """Learning check (several minutes): the spiking actor-critic on the fast preset reaches >= 99%
    deterministic success, and its successful flights then average <= 40.5 steps (full-thrust bound ~37.7)."""
    cfg = compose(
        "experiment=fast",
        "train.max_frames=294912",
        "logger=none",
        *QUIET,
    )
    run(cfg, str(tmp_path))
    rows = [line.split(",") for line in (tmp_path / "eval_history.csv").read_text().splitlines()[1:]]
    best = max(rows, key=lambda r: float(r[3]))
    assert float(best[3]) >= 0.99, [r[3] for r in rows]
    assert float(best[4]) <= 40.5, best


def test_fast_preset_is_deterministic_with_fixed_threads(compose, tmp_path):
    outs = []
    for name in ("a", "b"):
        cfg = compose(
            "experiment=fast",
            "collector.num_envs=8",
            "collector.frames_per_batch=128",
            "algorithm.minibatch_size=64",
            "train.max_frames=384",
            "train.eval_every=0",
            "runtime.threads=1",
            "logger=none",
            "train.progress=false",
            "train.report=false",
        )
        run(cfg, str(tmp_path / name))
        rows = (tmp_path / name / "episodes.csv").read_text().splitlines()
        outs.append([",".join(r.split(",")[:-1]) for r in rows])
    assert len(outs[0]) > 1 and outs[0] == outs[1]


def test_periodic_evaluation_does_not_change_training(compose, tmp_path):
    outs = []
    for every in (0, 1):
        cfg = compose(
            "experiment=fast",
            "model=ann",
            "collector.num_envs=8",
            "collector.frames_per_batch=256",
            "algorithm.minibatch_size=128",
            "train.max_frames=768",
            f"train.eval_every={every}",
            "train.eval_episodes=16",
            "runtime.threads=1",
            "logger=none",
            "train.progress=false",
            "train.report=false",
            "train.final_eval=false",
        )
        run(cfg, str(tmp_path / str(every)))
        rows = (tmp_path / str(every) / "episodes.csv").read_text().splitlines()
        outs.append([",".join(r.split(",")[:-1]) for r in rows])  # all but wall_time
    assert (tmp_path / "1" / "eval_history.csv").is_file() and not (tmp_path / "0" / "eval_history.csv").exists()
    assert len(outs[0]) > 1 and outs[0] == outs[1]


def test_linear_lr_schedule_decays_over_the_frame_budget(compose, tmp_path):
    cfg = compose(
        *TINY_FAST,
        "algorithm.minibatch_size=32",
        "algorithm.lr_schedule=linear",
        "train.max_frames=256",
        "algorithm.actor_lr=1e-3",
        "train.eval_every=0",
        "logger=csv",
        *QUIET,
    )
    run(cfg, str(tmp_path))
    lrs = [value for _, key, value in read_metrics(tmp_path) if key == "train/lr_actor"]
    # updates after 64, 128, 192, 256 frames: lr = 1e-3 * (1 - frames / 256)
    assert lrs == pytest.approx([1e-3 * 0.75, 1e-3 * 0.5, 1e-3 * 0.25, 0.0])


def test_malloc_tuning_is_accepted_or_a_clean_no_op():
    from uav_snn_rl.runtime import tune_malloc

    assert tune_malloc() in (True, False)  # never raises; True on glibc
    if sys.platform.startswith("linux") and "glibc" in platform.libc_ver()[0]:
        assert tune_malloc() is True


@pytest.mark.parametrize("target_kl,epochs", [(0.0, 4), (1e-12, 1)])
def test_target_kl_stops_the_epochs_early(compose, tmp_path, target_kl, epochs):
    cfg = compose(
        *TINY_FAST,
        "algorithm.minibatch_size=32",
        f"algorithm.target_kl={target_kl}",
        "train.max_frames=128",
        "train.eval_every=0",
        "logger=csv",
        *QUIET,
    )
    run(cfg, str(tmp_path))
    with open(tmp_path / "metrics.csv", newline="") as f:
        ran = [float(r["value"]) for r in csv.DictReader(f) if r["key"] == "train/epochs"]
    assert ran == [epochs, epochs]  # any update moves the policy by more than 1e-12 in its first epoch


@pytest.mark.parametrize("critic_after", [False, True])
def test_kl_stop_stops_the_actor_and_optionally_not_the_critic(compose, tmp_path, critic_after):
    from uav_snn_rl.training.ppo import PPOUpdate
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose(
        "experiment=online",
        "algorithm.target_kl=1e-12",
        "algorithm.epochs=5",
        f"algorithm.critic_after_kl_stop={critic_after}",
        "logger=none",
        *QUIET,
    )
    trainer = Trainer(cfg, tmp_path)
    collector = trainer.make_collector()
    batch = collector.collect_one()
    stats = PPOUpdate(trainer.parts, cfg.algorithm)(batch, 0.0)

    def steps(opt):
        return {int(state["step"]) for state in opt.state.values()}

    # full-batch epochs: the second one's KL (after one step) stops the actor after two
    assert stats["train/epochs"] == 2 and steps(trainer.parts.opt_actor) == {2}
    assert steps(trainer.parts.opt_critic) == ({5} if critic_after else {2})


@pytest.mark.parametrize("kl_target", [1e9, 1e-12])
def test_adaptive_lr_follows_the_kl(compose, tmp_path, kl_target):
    cfg = compose(
        *TINY_FAST,
        "algorithm.minibatch_size=32",
        "algorithm.lr_schedule=adaptive",
        "algorithm.actor_lr=1e-3",
        f"algorithm.kl_target={kl_target}",
        "train.max_frames=128",
        "train.eval_every=0",
        "logger=csv",
        *QUIET,
    )
    run(cfg, str(tmp_path))
    with open(tmp_path / "metrics.csv", newline="") as f:
        lrs = [float(r["value"]) for r in csv.DictReader(f) if r["key"] == "train/lr_actor"]
    if kl_target > 1:  # every KL is below half the target: the lr stays at the set 1e-3
        assert lrs == pytest.approx([1e-3, 1e-3])
    else:  # 8 steps per update; every step after the first moves the policy by more than 2e-12
        assert lrs[0] <= 1e-3 / 1.5**6 and lrs[1] < lrs[0]


def test_reward_scale_scales_the_critics_targets(compose, tmp_path):
    targets = {}
    for scale in (1.0, 0.01):
        cfg = compose(
            "experiment=fast",
            "model=ann",
            "collector.num_envs=4",
            "collector.frames_per_batch=512",
            "algorithm.minibatch_size=256",
            f"algorithm.reward_scale={scale}",
            "logger=none",
            "train.progress=false",
        )
        trainer = Trainer(cfg, tmp_path / str(scale))
        batch = trainer.make_collector().collect_one()
        raw = batch.get(("next", "reward")).clone()
        trainer.update(batch)
        assert torch.allclose(batch.get(("next", "reward")), raw * scale)
        targets[scale] = batch.get("value_target")
    # same seed, same batch; the bootstrap at the cut is the (untrained, same) critic's own value, unscaled
    done_rows = batch.get(("next", "done")).any(-2).squeeze(-1)
    assert done_rows.any()  # 128 steps per row: first episodes end inside the batch
    ends = batch.get(("next", "done"))[done_rows].squeeze(-1)
    first_done = ends.int().argmax(-1)
    for row, t_end in zip(done_rows.nonzero().squeeze(-1), first_done):
        assert torch.allclose(
            targets[0.01][row, : t_end + 1], 0.01 * targets[1.0][row, : t_end + 1], rtol=1e-4, atol=1e-5
        )


def test_a_users_own_experiment_yaml_composes_and_validates(tmp_path):
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "mine.yaml").write_text(
        "# @package _global_\nexperiment_name: mine\nseed: 3\nmodel:\n  num_steps: 10\n"
    )
    out = run_cli(["--cfg", "job", f"hydra.searchpath=[file://{tmp_path}]", "experiment=mine"], ROOT)
    assert out.returncode == 0, out.stderr
    assert "experiment_name: mine" in out.stdout and "num_steps: 10" in out.stdout


def test_speed_switches_live_in_the_runtime_group_only(compose):
    cfg = compose()
    science = {k for section in ("model", "algorithm", "collector", "env", "train") for k in cfg[section]}
    assert set(cfg.runtime) == {"threads", "tune_malloc", "kernel", "inference", "compile", "lean", "compile_dynamics"}
    assert not science & set(cfg.runtime)


def test_without_a_bar_progress_is_a_first_line_then_one_per_tenth_with_the_success_rate(capsys):
    from uav_snn_rl.training.progress import TrainProgress

    p = TrainProgress(bar=False, total=50, initial=0, unit="episode")
    for i in range(50):
        p.update(1, success=i / 50, reward=1.0, window=20.0)
    p.close()
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 11 and lines[0] == "[train] 0/50 episodes" and lines[1].startswith("[train] 5/50 episodes")
    assert lines[-1].startswith("[train] 50/50")
    assert lines[-1].endswith("success (last 100 episodes) 98%")


def test_the_lean_grad_clip_is_torchs_bit_for_bit():
    from uav_snn_rl.training.ppo import clip_grad_norm

    torch.manual_seed(0)
    for scale in (0.01, 10.0):  # below the limit (no clipping) and above it
        a = [torch.nn.Parameter(torch.randn(s)) for s in ((64, 256), (64,), (6, 64), (6,))]
        b = [torch.nn.Parameter(t.detach().clone()) for t in a]
        for x, y in zip(a, b):
            x.grad = torch.randn_like(x) * scale
            y.grad = x.grad.clone()
        assert torch.equal(clip_grad_norm(a, 1.0), torch.nn.utils.clip_grad_norm_(b, 1.0))
        assert all(torch.equal(x.grad, y.grad) for x, y in zip(a, b))
    meta = [torch.nn.Parameter(torch.zeros(3, device="meta"))]
    meta[0].grad = torch.zeros(3, device="meta")
    assert clip_grad_norm(meta, 1.0).device.type == "meta"  # another device: torch's own
