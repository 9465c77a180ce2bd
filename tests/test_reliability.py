"""Reliability: kill-and-resume gives the same episodes, bad checkpoints and bad input fail clearly."""

import csv
import signal
import subprocess
import sys
import time

import pytest
import torch

from tests.conftest import ROOT, run_cli

COMMON = ["train.episodes=8", "train.checkpoint_every=2", "logger=csv", "train.progress=false", "seed=5",
          "curriculum.warmup=6"]


def episodes(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


def test_sigkill_then_resume_gives_the_uninterrupted_episodes(tmp_path):
    ref = run_cli([*COMMON, f"hydra.run.dir={tmp_path}/ref"], ROOT)
    assert ref.returncode == 0, ref.stderr
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "uav_snn_rl.cli.train", *COMMON, f"hydra.run.dir={run_dir}"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = run_dir / "episodes.csv"
    deadline = time.time() + 240
    while time.time() < deadline:  # kill once a checkpoint exists and the run has moved past it
        if log.exists() and len(log.read_text().splitlines()) >= 4 and (run_dir / "checkpoints" / "last.pt").exists():
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(episodes(log)) < 8, "the run finished before it could be killed"
    resumed = run_cli([*COMMON, f"hydra.run.dir={run_dir}", "resume=true"], ROOT)
    assert resumed.returncode == 0, resumed.stderr
    assert episodes(log) == episodes(tmp_path / "ref" / "episodes.csv")


FAST = ["experiment=fast", "model=ann", "seed=5", "collector.num_envs=16", "collector.frames_per_batch=1024",
        "train.max_frames=24576", "train.checkpoint_every=1", "runtime.threads=1", "logger=csv",
        "train.progress=false", "train.final_eval=false", "train.report=false"]


def rows_without(path, column):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != column} for r in csv.DictReader(f)]


def test_fast_preset_sigkill_then_resume_gives_the_uninterrupted_run(tmp_path):
    """The vector collector's in-flight episodes are in the checkpoint: a resumed fast-preset run writes the
    same episodes and evaluations as one that was never killed (a half-written row is cut away)."""
    ref = run_cli([*FAST, f"hydra.run.dir={tmp_path}/ref"], ROOT)
    assert ref.returncode == 0, ref.stderr
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "uav_snn_rl.cli.train", *FAST, "train.eval_episodes=32",
                             "runtime.compile_dynamics=false", "train.video=0", f"hydra.run.dir={run_dir}"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    history = run_dir / "eval_history.csv"
    deadline = time.time() + 240
    while time.time() < deadline:  # kill after the third update, once its checkpoint exists
        if history.exists() and len(history.read_text().splitlines()) >= 4:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(history.read_text().splitlines()) < 25, "the run finished before it could be killed"
    with open(run_dir / "episodes.csv", "a") as f:
        f.write("999,12.5,3")  # a row cut in half by the kill
    resumed = run_cli([*FAST, f"hydra.run.dir={run_dir}", "resume=true"], ROOT)
    assert resumed.returncode == 0, resumed.stderr
    assert rows_without(run_dir / "episodes.csv", "wall_time") == rows_without(tmp_path / "ref" / "episodes.csv",
                                                                              "wall_time")
    assert rows_without(history, "train_time_s") == rows_without(tmp_path / "ref" / "eval_history.csv",
                                                                 "train_time_s")


def test_sigterm_checkpoints_and_stops(tmp_path):
    run_dir = tmp_path / "term"
    proc = subprocess.Popen([sys.executable, "-m", "uav_snn_rl.cli.train", "train.episodes=500", "logger=none",
                             "train.progress=false", "train.checkpoint_every=1000", f"hydra.run.dir={run_dir}"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    log = run_dir / "episodes.csv"
    deadline = time.time() + 240
    while time.time() < deadline and not (log.exists() and len(log.read_text().splitlines()) >= 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=120)
    data = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)
    assert data["episode"] == len(episodes(log)) >= 2


def test_corrupt_checkpoint_is_one_clear_message(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    out = run_cli(["train.episodes=1", "logger=none", f"resume={bad}", f"hydra.run.dir={tmp_path}/r"], ROOT)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "bad.pt" in out.stderr and "corrupt" in out.stderr


def test_truncated_and_mismatched_checkpoints(tmp_path):
    ok = run_cli(["train.episodes=1", "logger=none", "train.progress=false", "model.hidden=[16,8]",
                  f"hydra.run.dir={tmp_path}/small"], ROOT)
    assert ok.returncode == 0, ok.stderr
    good = tmp_path / "small" / "checkpoints" / "last.pt"
    truncated = tmp_path / "trunc.pt"
    truncated.write_bytes(good.read_bytes()[:1000])
    out = run_cli(["logger=none", f"resume={truncated}", f"hydra.run.dir={tmp_path}/t"], ROOT)
    assert out.returncode == 2 and "trunc.pt" in out.stderr and "Traceback" not in out.stderr
    out = run_cli(["logger=none", f"resume={good}", f"hydra.run.dir={tmp_path}/m"], ROOT)
    assert out.returncode == 2 and "model.hidden" in out.stderr and "Traceback" not in out.stderr


def test_resume_true_without_checkpoint(tmp_path):
    out = run_cli(["logger=none", "resume=true", f"hydra.run.dir={tmp_path}/none"], ROOT)
    assert out.returncode == 2 and "no checkpoint" in out.stderr


@pytest.mark.parametrize("args,needle", [
    (["checkpoint=/nonexistent/x.pt"], "does not exist"),
    (["policy=learned"], "needs checkpoint"),
    (["policy=pilot"], "policy='pilot' is invalid"),
])
def test_eval_bad_paths(tmp_path, args, needle):
    out = subprocess.run([sys.executable, "-m", "uav_snn_rl.cli.evaluate", *args, "episodes=4",
                          f"hydra.run.dir={tmp_path}/e"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and needle in out.stderr and "Traceback" not in out.stderr
