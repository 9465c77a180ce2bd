"""Evaluation: baselines, spike metrics, SynOp/energy counting, and eval.json -> report."""

import csv
import json

import pytest
import torch

from uav_snn_rl.envs import EnvSpec
from uav_snn_rl.envs.dynamics import TaskParams
from uav_snn_rl.evaluation.baselines import time_optimal_steps
from uav_snn_rl.evaluation.evaluate import evaluate
from uav_snn_rl.evaluation.spikes import SpikeRecorder, energy_per_decision
from uav_snn_rl.models import make_actor
from uav_snn_rl.reporting.report import write_report


def test_synop_counting_on_a_tiny_network():
    # 2 inputs -> 3 -> 2 hidden -> 4 outputs; 5 spikes in layer 1 and 2 in layer 2 per decision
    e = energy_per_decision([5.0, 2.0], in_features=2, hidden=[3, 2], outputs=4)
    assert e["snn_first_layer_macs"] == 2 * 3
    assert e["snn_synops"] == 5 * 2 + 2 * 4  # spikes x fan-out of the next layer
    assert e["snn_pj_per_decision"] == pytest.approx(4.6 * 6 + 0.9 * 18)
    assert e["ann_macs"] == 2 * 3 + 3 * 2 + 2 * 4
    assert e["ann_pj_per_decision"] == pytest.approx(4.6 * 20)


def test_spike_recorder_on_known_trains():
    rec = SpikeRecorder((2,), num_steps=4)
    train = torch.zeros(4, 3, 2)  # T=4, B=3 decisions, N=2 neurons
    train[0, 0, 0] = train[1, 0, 0] = 1  # decision 0: 2 spikes of neuron 0 at steps 0, 1
    train[3, 1, 0] = 1  # decision 1: 1 spike
    rec.add([train], torch.tensor([True, True, False]))  # decision 2 is masked out
    s = rec.summary()["layer1"]
    assert s["spikes_per_decision"] == 1.5
    assert s["firing_rate_per_step"] == pytest.approx(1.5 / (2 * 4))
    assert s["temporal_sparsity"] == pytest.approx(5 / 8)  # steps without a spike, of 2 decisions x 4 steps
    assert s["silent_fraction"] == 0.5  # neuron 1 never fired


def test_pd_baseline_flies_the_task_near_the_time_optimal_bound():
    params = TaskParams()
    r = evaluate("pd", EnvSpec(params=params), episodes=64, seed=1)
    assert r["success_rate"] == 1.0 and r["events"]["success"] == 64
    assert r["success_ci95"][0] > 0.9
    assert abs(r["mean_steps_success"] - time_optimal_steps(params)) <= 1.0
    assert time_optimal_steps(params) == 38


def test_random_baseline_rarely_succeeds():
    r = evaluate("random", EnvSpec(), episodes=64, seed=0)
    assert r["success_rate"] < 0.2 and sum(r["events"].values()) == 64


def test_learned_policy_eval_to_report(tmp_path):
    torch.manual_seed(0)
    r = evaluate("learned", EnvSpec(), episodes=16, seed=0, actor=make_actor(), trajectories=4)
    assert set(r["spikes"]) >= {"layer1", "layer2", "time_base"} and r["spikes"]["decisions"] > 0
    assert 0 < r["energy"]["snn_pj_per_decision"] < r["energy"]["ann_pj_per_decision"]
    assert len(r["trajectories"]) == 4 and len(r["trajectories"][0]["xyz"]) >= 2
    with open(tmp_path / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "reward", "steps", "windows_passed", "success", "window_size", "event", "wall_time"])
        w.writerow([1, -50.0, 30, 0, 0, 60.0, "missed_window", 1.0])
    (tmp_path / "eval.json").write_text(json.dumps(r))
    report = write_report(tmp_path).read_text()
    assert "Spiking activity" in report and "layer1" in report
    assert (tmp_path / "figures" / "trajectories_3d.png").stat().st_size > 0


def test_uav_snn_eval_writes_an_animation_of_n_flights(tmp_path, capsys):
    from omegaconf import OmegaConf
    from PIL import Image

    from uav_snn_rl.checkpoint import save_checkpoint
    from uav_snn_rl.cli.evaluate import EvalConfig, run_eval
    from uav_snn_rl.envs.config import EnvConfig

    torch.manual_seed(0)
    save_checkpoint(
        tmp_path / "final.pt",
        {
            "model_config": {"name": "ann"},
            "actor": make_actor(OmegaConf.create({"name": "ann"})).state_dict(),
            "env_config": OmegaConf.to_container(OmegaConf.structured(EnvConfig)),
        },
    )
    cfg = OmegaConf.structured(
        EvalConfig(
            checkpoint=str(tmp_path / "final.pt"), episodes=6, video=3, baselines=False, trajectories=2, progress=False
        )
    )
    results = run_eval(cfg, str(tmp_path / "eval"))
    gif = Image.open(tmp_path / "eval" / "flights.gif")
    assert gif.n_frames >= 2 and len(results["trajectories"]) == 3  # video=3 keeps 3 flights, more than 2
    out = capsys.readouterr().out
    assert "flights.gif" in out and ("flights.mp4" in out or "ffmpeg" in out)


def test_eval_progress_off_a_terminal_is_a_few_lines(tmp_path, capsys):
    """Without a terminal (a log, a CI job) the evaluation's progress is a line at its first step and one per
    tenth of the episodes, not one per env step."""
    from omegaconf import OmegaConf

    from uav_snn_rl.cli.evaluate import EvalConfig, run_eval

    cfg = OmegaConf.structured(EvalConfig(policy="pd", episodes=64, baselines=False, progress=True))
    run_eval(cfg, str(tmp_path / "eval"))
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("[eval]")]
    assert 2 <= len(lines) <= 12, lines
    assert lines[0].startswith("[eval] 0/64 episodes") and lines[-1].startswith("[eval] 64/64 episodes")
    assert "success (so far)" in lines[-1]
