"""Reliability: kill-and-resume gives the same episodes, bad checkpoints and bad input fail clearly."""

import contextlib
import csv
import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.conftest import ROOT, run_cli
from uav_snn_rl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

COMMON = [
    "train.episodes=8",
    "train.checkpoint_every=2",
    "logger=csv",
    "train.progress=false",
    "seed=5",
    "curriculum.warmup=6",
]


def episodes(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


# the online preset keeps more state between episodes: running advantage moments, the KL stop, lr and std schedules
@pytest.mark.parametrize(
    "preset", [[], ["experiment=online", "train.episodes=8", "train.eval_every=3"]], ids=["paper", "online"]
)
def test_sigkill_then_resume_gives_the_uninterrupted_episodes(tmp_path, preset):
    common = [*COMMON, *preset]
    ref = run_cli([*common, f"hydra.run.dir={tmp_path}/ref"], ROOT)
    assert ref.returncode == 0, ref.stderr
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "uav_snn_rl.cli.train", *common, f"hydra.run.dir={run_dir}"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    log = run_dir / "episodes.csv"
    deadline = time.time() + 240
    while time.time() < deadline:  # kill once a checkpoint exists and the run has moved past it
        if log.exists() and len(log.read_text().splitlines()) >= 4 and (run_dir / "checkpoints" / "last.pt").exists():
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(episodes(log)) < 8, "the run finished before it could be killed"
    resumed = run_cli([*common, f"hydra.run.dir={run_dir}", "resume=true"], ROOT)
    assert resumed.returncode == 0, resumed.stderr
    assert episodes(log) == episodes(tmp_path / "ref" / "episodes.csv")
    if preset:  # the periodic evaluations and the per-update statistics continue as well (wall clock aside)

        def same_science(rows):
            return [r for r in rows if not r.get("key", "").startswith("time/") and r.get("key") != "eval/train_time_s"]

        for name in ("eval_history.csv", "metrics.csv"):
            ref_rows = rows_without(tmp_path / "ref" / name, "train_time_s")
            got = rows_without(run_dir / name, "train_time_s")
            assert same_science(got) == same_science(ref_rows), name


FAST = [
    "experiment=fast",
    "model=ann",
    "seed=5",
    "collector.num_envs=16",
    "collector.frames_per_batch=1024",
    "train.max_frames=24576",
    "train.checkpoint_every=1",
    "runtime.threads=1",
    "logger=csv",
    "train.progress=false",
    "train.final_eval=false",
    "train.report=false",
]


def rows_without(path, column):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != column} for r in csv.DictReader(f)]


def test_fast_preset_sigkill_then_resume_gives_the_uninterrupted_run(tmp_path):
    """The vector collector's in-flight episodes are in the checkpoint: a resumed fast-preset run writes the
    same episodes and evaluations as one that was never killed (a half-written row is cut away)."""
    ref = run_cli([*FAST, f"hydra.run.dir={tmp_path}/ref"], ROOT)
    assert ref.returncode == 0, ref.stderr
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uav_snn_rl.cli.train",
            *FAST,
            "train.eval_episodes=32",
            "runtime.compile_dynamics=false",
            "train.video=0",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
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
    assert rows_without(run_dir / "episodes.csv", "wall_time") == rows_without(
        tmp_path / "ref" / "episodes.csv", "wall_time"
    )
    assert rows_without(history, "train_time_s") == rows_without(tmp_path / "ref" / "eval_history.csv", "train_time_s")


def start_until_episodes(args, run_dir, episodes_written: int = 2):
    """A training subprocess, returned once its episodes.csv has this many rows."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "uav_snn_rl.cli.train", *args],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    log = run_dir / "episodes.csv"
    deadline = time.time() + 240
    while time.time() < deadline and not (log.exists() and len(log.read_text().splitlines()) > episodes_written):
        time.sleep(0.05)
    return proc, log


def test_sigterm_checkpoints_and_stops(tmp_path):
    run_dir = tmp_path / "term"
    args = ["train.episodes=500", "logger=none", "train.progress=false", "train.checkpoint_every=1000"]
    proc, log = start_until_episodes([*args, f"hydra.run.dir={run_dir}"], run_dir)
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
    ok = run_cli(
        [
            "train.episodes=1",
            "logger=none",
            "train.progress=false",
            "model.hidden=[16,8]",
            f"hydra.run.dir={tmp_path}/small",
        ],
        ROOT,
    )
    assert ok.returncode == 0, ok.stderr
    good = tmp_path / "small" / "checkpoints" / "last.pt"
    truncated = tmp_path / "trunc.pt"
    truncated.write_bytes(good.read_bytes()[:1000])
    out = run_cli(["logger=none", f"resume={truncated}", f"hydra.run.dir={tmp_path}/t"], ROOT)
    assert out.returncode == 2 and "trunc.pt" in out.stderr and "Traceback" not in out.stderr
    out = run_cli(["logger=none", f"resume={good}", f"hydra.run.dir={tmp_path}/m"], ROOT)
    assert out.returncode == 2 and "model.hidden" in out.stderr and "Traceback" not in out.stderr
    # a checkpoint from before a setting existed: the setting counts as its default there, so the run resumes
    data = load_checkpoint(good)
    for key in ("advantage_stats", "advantage_decay", "final_max_std"):
        del data["config"]["algorithm"][key]
    del data["config"]["task"]  # from before the task family: the paper's task
    data.pop("advantage_norm")
    older = tmp_path / "older.pt"
    save_checkpoint(older, data)
    args = ["train.episodes=2", "logger=none", "train.progress=false", "model.hidden=[16,8]"]
    out = run_cli([*args, f"resume={older}", f"hydra.run.dir={tmp_path}/o"], ROOT)
    assert out.returncode == 0, out.stderr
    out = run_cli([*args, "algorithm.advantage_stats=running", f"resume={older}", f"hydra.run.dir={tmp_path}/p"], ROOT)
    assert out.returncode == 2 and "algorithm.advantage_stats" in out.stderr and "Traceback" not in out.stderr


def test_a_checkpoint_of_another_task_is_refused_in_one_line_naming_task(tmp_path):
    args = ["logger=none", "train.progress=false", "train.final_eval=false", "train.video=0", "train.report=false"]
    run_dir = tmp_path / "offsets"
    ok = run_cli([*args, "task=offsets", "train.episodes=1", f"hydra.run.dir={run_dir}"], ROOT)
    assert ok.returncode == 0, ok.stderr
    out = run_cli([*args, "task=full", "train.episodes=2", "resume=true", f"hydra.run.dir={run_dir}"], ROOT)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().count("\n") == 0 and "task.name is 'offsets' there, 'full' here" in out.stderr
    # a checkpoint from before a task setting existed, however deep: the setting counts as its default there
    data = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    del data["config"]["task"]["heldout"]["gust_theta"]
    older = tmp_path / "older.pt"
    save_checkpoint(older, data)
    out = run_cli([*args, "task=offsets", "train.episodes=2", f"resume={older}", f"hydra.run.dir={tmp_path}/o"], ROOT)
    assert out.returncode == 0, out.stderr


def test_resume_true_without_checkpoint(tmp_path):
    out = run_cli(["logger=none", "resume=true", f"hydra.run.dir={tmp_path}/none"], ROOT)
    assert out.returncode == 2 and "no checkpoint" in out.stderr


@pytest.mark.parametrize(
    "args,needle",
    [
        (["checkpoint=/nonexistent/x.pt"], "does not exist"),
        (["policy=learned"], "needs checkpoint"),
        (["policy=pilot"], "policy='pilot' is invalid"),
    ],
)
def test_eval_bad_paths(tmp_path, args, needle):
    out = subprocess.run(
        [sys.executable, "-m", "uav_snn_rl.cli.evaluate", *args, "episodes=4", f"hydra.run.dir={tmp_path}/e"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and needle in out.stderr and "Traceback" not in out.stderr


# --------------------------------------------------------------------------------- resume=auto, SIGUSR2


def test_resume_auto_skips_a_finished_run_resumes_a_checkpointed_one_and_starts_the_rest(compose, tmp_path):
    from uav_snn_rl.cli.train import resolve_auto_resume

    run = tmp_path / "run"
    cfg = compose("resume=auto")
    assert resolve_auto_resume(cfg, str(run)) == "start" and cfg.resume is False
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(b"")
    cfg = compose("resume=auto")
    assert resolve_auto_resume(cfg, str(run)) == "resume" and cfg.resume is True
    (run / "checkpoints" / "final.pt").write_bytes(b"")  # killed during the final evaluation: no eval.json yet
    assert resolve_auto_resume(compose("resume=auto"), str(run)) == "resume"
    assert resolve_auto_resume(compose("resume=auto", "train.final_eval=false"), str(run)) == "skip"
    (run / "eval.json").write_text("{}")
    assert resolve_auto_resume(compose("resume=auto"), str(run)) == "skip"
    cfg = compose("resume=false")
    assert resolve_auto_resume(cfg, str(run)) is None and cfg.resume is False


@pytest.mark.parametrize(
    "value,ok",
    [("auto", True), ("AUTO", True), ("true", True), ("false", True), ("atuo", False), ("7", False), ("[1]", False)],
)
def test_resume_values(compose, tmp_path, value, ok):
    from uav_snn_rl.training.config import ConfigError, validate

    cfg = compose(f"resume={value}")
    if ok:
        validate(cfg)
    else:
        with pytest.raises(ConfigError, match=r"^resume=.* is invalid: must be false, true, auto or the path of a"):
            validate(cfg)
    (tmp_path / "c.pt").write_bytes(b"")
    validate(compose(f"resume={tmp_path / 'c.pt'}"))


def test_sigusr2_checkpoints_and_stops_and_the_run_resumes(tmp_path):
    """SIGUSR2 (what submitit has SLURM send before a time limit) stops a plain run the way SIGTERM does."""
    run_dir = tmp_path / "usr2"
    args = [
        "train.episodes=40",
        "logger=none",
        "train.progress=false",
        "train.checkpoint_every=1000",
        "train.eval_episodes=4",
        "train.report=false",
        "runtime.threads=1",
        f"hydra.run.dir={run_dir}",
    ]
    proc, log = start_until_episodes(args, run_dir)
    proc.send_signal(signal.SIGUSR2)
    assert proc.wait(timeout=120) == 130, proc.stderr.read()
    assert "interrupted" in proc.stderr.read()
    stopped_at = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["episode"]
    assert stopped_at == len(episodes(log)) >= 2 and stopped_at < 40
    resumed = run_cli([*args, "resume=auto"], ROOT)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming from checkpoints/last.pt" in resumed.stdout and len(episodes(log)) == 40


def _submitit_task_pid(folder) -> int | None:
    """The pid of the submitit task whose command names ``folder`` (python -m submitit.core._submit FOLDER/...)."""
    for proc in Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if "submitit.core._submit" in cmd and any(c.startswith(str(folder)) for c in cmd):
            return int(proc.name)
    return None


@pytest.mark.timeout(300)
def test_submitit_requeues_a_job_signalled_with_usr2_and_it_resumes_to_the_uninterrupted_episodes(tmp_path):
    """Hydra's submitit launcher with submitit's local executor, which requeues a job the way SLURM does: USR2
    checkpoints through the trainer, the requeued job resumes it (resume=auto) and ends with the same episodes."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    common = [
        "logger=csv",
        "train.progress=false",
        "seed=5",
        "curriculum.warmup=6",
        "train.episodes=30",
        "train.checkpoint_every=1000",
        "train.eval_episodes=4",
        "train.report=false",
        "train.video=0",
        "runtime.compile_dynamics=false",
        "runtime.threads=1",
    ]  # (one thread: fast beside other work)
    ref = subprocess.Popen(
        [sys.executable, "-m", "uav_snn_rl.cli.train", *common, f"hydra.run.dir={tmp_path}/ref"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    sweep = tmp_path / "sweep"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uav_snn_rl.cli.train",
            "-m",
            "hydra/launcher=submitit_local",
            *common,
            "resume=auto",
            f"hydra.sweep.dir={sweep}",
        ],
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.time() + 240
        while time.time() < deadline and not any(
            len(p.read_text().splitlines()) >= 3 for p in sweep.glob("*/episodes.csv")
        ):
            time.sleep(0.05)
        pid = _submitit_task_pid(sweep)
        assert pid is not None, "no submitit task found"
        os.kill(pid, signal.SIGUSR2)
        assert proc.wait(timeout=240) == 0, proc.stderr.read()[-3000:]
        assert ref.wait(timeout=240) == 0
    finally:  # (submitit's job controller is in the sweep's process group)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        ref.kill()
    (run,) = [p.parent for p in sweep.glob("*/episodes.csv")]
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.*"))
    assert "Requeued job" in logs and "resuming from checkpoints/last.pt" in logs
    assert (run / "eval.json").is_file()
    assert episodes(run / "episodes.csv") == episodes(tmp_path / "ref" / "episodes.csv")


# ------------------------------------------------------------------------------------ bad places to write


@pytest.mark.parametrize("mode,key", [("run", "hydra.run.dir"), ("sweep", "hydra.sweep.dir")])
def test_a_run_dir_that_cannot_be_made_is_one_line(tmp_path, mode, key):
    (tmp_path / "file").write_text("a file, not a folder")  # root writes anywhere: a file in the path stops it
    target = tmp_path / "file" / "run"
    out = run_cli([*(["-m"] if mode == "sweep" else []), "train.episodes=1", "logger=none", f"{key}={target}"], ROOT)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [f"error: cannot write {mode} directory {target}: Not a directory"]


# a full disk from the second checkpoint on: the write gets part way, then ENOSPC (as a real full disk does)
FULL_DISK = """
import errno, sys, torch
real_save, calls = torch.save, []
def save(obj, f, *args, **kwargs):
    calls.append(1)
    if len(calls) == 1:
        return real_save(obj, f, *args, **kwargs)
    f.write(b"PK half a checkpoint")
    raise OSError(errno.ENOSPC, "No space left on device")
torch.save = save
from uav_snn_rl.cli.train import main
sys.argv[0] = "uav-snn-train"
main()
"""


def test_a_full_disk_at_checkpoint_time_is_one_line_and_keeps_the_last_good_checkpoint(tmp_path):
    run_dir = tmp_path / "full"
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            FULL_DISK,
            *COMMON,
            "train.eval_episodes=4",
            "train.video=0",
            "runtime.compile_dynamics=false",
            "runtime.threads=1",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 2
    last = run_dir / "checkpoints" / "last.pt"
    lines = out.stderr.strip().splitlines()  # (the progress lines of train.progress=false before it)
    assert lines[-1] == f"error: cannot write checkpoint {last}: No space left on device"
    assert "Traceback" not in out.stderr and sum(line.startswith("error") for line in lines) == 1
    assert os.listdir(run_dir / "checkpoints") == ["last.pt"]  # no temporary file left behind
    assert load_checkpoint(last)["episode"] == 2  # the checkpoint before the disk filled up


def test_save_checkpoint_on_a_really_full_device_keeps_the_previous_one(tmp_path, monkeypatch):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"episode": 1})
    tmp = tmp_path / f".last.pt.tmp{os.getpid()}"
    tmp.symlink_to("/dev/full")  # the temporary file save_checkpoint writes: every write fails with ENOSPC
    with pytest.raises(CheckpointError, match=f"^cannot write checkpoint {path}: No space left on device$"):
        save_checkpoint(path, {"episode": 2, "big": torch.zeros(100_000)})
    assert os.listdir(tmp_path) == ["last.pt"] and load_checkpoint(path)["episode"] == 1

    # torch's zip writer reports a failed write as a RuntimeError raised while handling the OSError
    def zip_writer_failure(obj, f, *args, **kwargs):
        try:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError:
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 768 vs 662") from None

    monkeypatch.setattr(torch, "save", zip_writer_failure)
    with pytest.raises(CheckpointError, match="No space left on device"):
        save_checkpoint(path, {"episode": 3})
    assert os.listdir(tmp_path) == ["last.pt"]


def test_a_fresh_start_in_a_used_run_dir_drops_the_earlier_attempts_rows(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "eval_history.csv").write_text(
        "updates,frames,train_time_s,success_rate,mean_steps_success\n9,9,9,9,9\n"
    )
    (run_dir / "metrics.csv").write_text("step,key,value\n999,stale,1.0\n")
    out = run_cli([*FAST, "train.max_frames=2048", f"hydra.run.dir={run_dir}"], ROOT)
    assert out.returncode == 0, out.stderr
    assert [r["updates"] for r in rows_without(run_dir / "eval_history.csv", "train_time_s")] == ["1", "2"]
    assert "stale" not in (run_dir / "metrics.csv").read_text()


def test_a_resumed_run_continues_the_same_offline_wandb_run(tmp_path):
    run_dir = tmp_path / "wb"
    args = [
        "train.checkpoint_every=2",
        "logger=wandb",
        "train.progress=false",
        "train.final_eval=false",
        "train.report=false",
        "runtime.threads=1",
        f"hydra.run.dir={run_dir}",
    ]
    first = run_cli(["train.episodes=2", *args], ROOT)
    assert first.returncode == 0, first.stderr
    run_id = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["run_id"]
    resumed = run_cli(["train.episodes=4", "resume=true", *args], ROOT)
    assert resumed.returncode == 0, resumed.stderr
    assert torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["run_id"] == run_id
    runs = sorted(p.name for p in (run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 2 and all(name.endswith(f"-{run_id}") for name in runs)
