"""Multi-seed sweeps: every conf/sweep config composes (joblib locally, submitit on SLURM), env=no_shaping, and
the aggregation of a sweep directory against hand-computed means and intervals."""

import contextlib
import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.conftest import ROOT, _short_run_defaults, run_cli
from uav_snn_rl.cli.aggregate import main as aggregate_main
from uav_snn_rl.conf import CONF_DIR
from uav_snn_rl.reporting import runs, stats, tables
from uav_snn_rl.training.config import validate

SWEEPS = sorted(p.stem for p in (ROOT / "conf" / "sweep").glob("*.yaml"))
# the swept parameter (beside seed) of each sweep and its values
SWEPT = {
    "default": {"model": ["snn", "ann"]},
    "ablate_T": {"model.num_steps": ["5", "10", "20"]},
    "ablate_beta": {"model.beta": ["0.8", "0.9", "0.95"]},
    "ablate_curriculum": {"curriculum": ["paper", "none"]},
    "ablate_shaping": {"env": ["default", "no_shaping"]},
    "task_family": {"task": ["offsets", "shapes", "corridor", "wind", "full"], "model": ["snn", "ann"]},
    "quadrotor": {"task": ["paper", "offsets", "full"], "model": ["snn", "ann"]},
    "online": {"model": ["snn", "ann"]},
    "ablate_online": {
        "+online_ablation": [
            "full",
            "paper_readout",
            "learned_std",
            "batch_advantage",
            "no_reward_scale",
            "no_kl_stop",
            "constant_lr",
            "paper_lr",
        ]
    },
}
ONLINE_SWEEPS = {"online", "ablate_online"}  # on the online preset
SEEDS = {"task_family": ["0", "1", "2"], "quadrotor": ["0", "1", "2"]}  # the others: 0-4
# on a batched preset, with the name, budget and body the sweep states (the others: the paper protocol)
BATCHED_SWEEPS = {
    "task_family": ("family", 600_000, "point_mass"),
    "quadrotor": ("quadrotor", 600_000, "quadrotor"),
}
JOBLIB = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
SLURM = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
SHAPING = ("progress_coeff", "align_max", "align_coeff", "stability_coeff", "corridor_bonus")


def compose_hydra(*overrides):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


# ------------------------------------------------------------------------------------------------- configs


def test_all_sweeps_are_tested():
    assert set(SWEEPS) == set(SWEPT)


@pytest.mark.parametrize("name", SWEEPS)
def test_sweep_config_composes(name):
    cfg = compose_hydra(f"+sweep={name}")
    h = OmegaConf.to_container(cfg.hydra, resolve=False)
    params = h["sweeper"]["params"]
    assert set(params) == {"seed", *SWEPT[name]}
    assert [s.strip() for s in str(params["seed"]).split(",")] == SEEDS.get(name, ["0", "1", "2", "3", "4"])
    for key, values in SWEPT[name].items():
        assert [s.strip() for s in str(params[key]).split(",")] == values
    assert h["launcher"]["_target_"] == JOBLIB and h["launcher"]["n_jobs"] == 2
    assert h["runtime"]["choices"]["hydra/launcher"] == "local"
    assert h["sweep"]["dir"].startswith(f"multirun/{name}/")
    assert {"sweep", "resume", "logger"} <= set(h["job"]["config"]["override_dirname"]["exclude_keys"])
    assert cfg.logger.group == name and cfg.train.progress is False
    assert cfg.resume == "auto"  # run again in the same sweep dir: finished jobs skipped, the rest resumed or started
    if name in BATCHED_SWEEPS:  # the fast or the family preset underneath, with the budget the sweep states
        preset, frames, body = BATCHED_SWEEPS[name]
        assert (cfg.experiment_name, cfg.train.max_frames, cfg.body) == (preset, frames, body)
        assert cfg.collector.kind == "vector"
    else:  # the paper protocol underneath, or its online preset
        name_of = "online" if name in ONLINE_SWEEPS else "paper"
        assert cfg.experiment_name == name_of and cfg.train.episodes == 3000 and cfg.collector.kind == "episode"


@pytest.mark.parametrize("name", SWEEPS)
def test_every_swept_job_config_is_valid(name):
    keys = list(SWEPT[name])
    seeds = (SEEDS.get(name, ["0", "4"])[0], SEEDS.get(name, ["0", "4"])[-1])
    for *values, seed in itertools.product(*SWEPT[name].values(), seeds):
        cfg = compose_hydra(f"+sweep={name}", *(f"{k}={v}" for k, v in zip(keys, values)), f"seed={seed}")
        validate(cfg)
        assert cfg.seed == int(seed)
    assert compose_hydra(f"+sweep={name}", "curriculum=none").curriculum.enabled is False


@pytest.mark.parametrize("launcher", ["submitit_slurm", "slurm"])
def test_sweep_on_slurm_composes(launcher):
    cfg = compose_hydra("+sweep=default", f"hydra/launcher={launcher}")
    assert cfg.hydra.launcher._target_ == SLURM
    assert OmegaConf.to_container(cfg.hydra.sweeper.params) == {"seed": "0,1,2,3,4", "model": "snn,ann"}
    if launcher == "slurm":
        la = cfg.hydra.launcher
        assert (la.cpus_per_task, la.mem_gb, la.timeout_min) == (2, 8, 720)
        assert (la.signal_delay_s, la.max_num_timeout) == (120, 5)  # USR2 2 min before the end; requeues


def test_no_shaping_zeroes_the_shaping_terms_only():
    shaped = OmegaConf.to_container(compose_hydra().env)
    plain = OmegaConf.to_container(compose_hydra("env=no_shaping").env)
    assert shaped.keys() == plain.keys()
    for k in SHAPING:
        assert plain[k] == 0.0 and shaped[k] != 0.0
    assert {k: v for k, v in plain.items() if k not in SHAPING} == {k: v for k, v in shaped.items() if k not in SHAPING}


# ------------------------------------------------------------------------------------------------ statistics


def test_mean_ci_bootstrap():
    """The percentile bootstrap of tests/test_reporting.py; with two or three seeds it is their [min, max]."""
    assert stats.mean_ci([]) == {"mean": None, "low": None, "high": None, "n": 0}
    assert stats.mean_ci([7.0, None]) == {"mean": 7.0, "low": 7.0, "high": 7.0, "n": 1}
    assert stats.mean_ci([1.0, 2.0, 3.0]) == {"mean": 2.0, "low": 1.0, "high": 3.0, "n": 3}


def test_episodes_to_threshold_needs_a_full_window():
    rows = [{"episode": i + 1, "success": 1} for i in range(99)]
    assert stats.episodes_to_threshold(rows) is None  # no full window of 100 yet
    rows = [{"episode": i + 1, "success": int(i >= 10)} for i in range(200)]
    assert stats.episodes_to_threshold(rows) == 100  # 90 of episodes 1-100


def test_lowest_rolling_success_after_first_reaching_90():
    assert stats.lowest_after_threshold([{"episode": i + 1, "success": 0} for i in range(300)]) is None
    # 100 successes, then 30 failures, then successes: the window ending at episode 130 holds 70 of 100
    succ = [1] * 100 + [0] * 30 + [1] * 170
    rows = [{"episode": i + 1, "success": s} for i, s in enumerate(succ)]
    assert stats.lowest_after_threshold(rows) == pytest.approx(70.0)
    # failures before the first 90% window do not count
    rows = [{"episode": i + 1, "success": s} for i, s in enumerate([0] * 50 + [1] * 250)]
    assert stats.lowest_after_threshold(rows) == pytest.approx(90.0)  # the first window at 90%, then higher


def test_final_opening_rows_are_the_episodes_after_the_curriculum():
    rows = [{"episode": i + 1, "success": 1, "window_size": w} for i, w in enumerate([60.0, 40.0, 20.0, 20.0])]
    assert [r["episode"] for r in runs.at_final_opening(rows)] == [3, 4]
    assert runs.at_final_opening([]) == []


# ----------------------------------------------------------------------------------------- synthetic sweep


def _write_run(path: Path, overrides, successes, wall_time, eval_json=None):
    (path / ".hydra").mkdir(parents=True)
    (path / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    with open(path / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "reward", "steps", "windows_passed", "success", "window_size", "event", "wall_time"])
        for i, s in enumerate(successes):
            w.writerow(
                [i + 1, 400.0 if s else -50.0, 40, 3 if s else 0, s, 20.0, "success" if s else "timeout", 0.1 * (i + 1)]
            )
    (path / "summary.json").write_text(json.dumps({"episodes": len(successes), "wall_time_s": wall_time}))
    if eval_json is not None:
        (path / "eval.json").write_text(json.dumps(eval_json))


def _eval(rate, spikes=None, snn_pj=None, ann_pj=5000.0):
    out = {
        "policy": "learned",
        "episodes": 1000,
        "success_rate": rate,
        "energy": {"ann_pj_per_decision": ann_pj, "formula": "..."},
    }
    if spikes is not None:
        out["spikes"] = {
            f"layer{i + 1}": {"spikes_per_decision": s, "firing_rate_per_step": 0.1} for i, s in enumerate(spikes)
        }
        out["spikes"].update(time_base="one SNN step = 1 ms", decisions=1234)
        out["energy"]["snn_pj_per_decision"] = snn_pj
    return out


@pytest.fixture
def sweep_dir(tmp_path):
    """2 groups x 2 seeds. snn: 3000 episodes (block 2001-3000 used); ann: 500 episodes (last 20% used)."""
    root = tmp_path / "multirun" / "default" / "2026-01-01_00-00-00"
    common = ["+sweep=default", "logger=none", "train.progress=false"]
    # snn seed 0: fails episodes 1-1000, then always succeeds -> last block 100%, 90 of 100 at episode 1090
    _write_run(
        root / "model=snn,seed=0",
        ["seed=0", "model=snn", *common],
        [int(e > 1000) for e in range(1, 3001)],
        100.0,
        _eval(0.9, [100.0, 20.0], 1000.0),
    )
    # snn seed 1: succeeds from episode 1501 (90 of 100 at 1590); in 2001-3000 every 5th episode fails -> 80%
    _write_run(
        root / "model=snn,seed=1",
        ["seed=1", "model=snn", "+sweep=default", "logger=csv"],
        [int(e > 1500 and not (e > 2000 and e % 5 == 0)) for e in range(1, 3001)],
        200.0,
        _eval(0.8, [80.0, 10.0], 800.0),
    )
    # ann seed 0: every 2nd episode succeeds -> last 20% (401-500) 50%, never 90%
    _write_run(
        root / "model=ann,seed=0",
        ["seed=0", "model=ann", *common],
        [int(e % 2 == 0) for e in range(1, 501)],
        10.0,
        _eval(0.5),
    )
    # ann seed 1: never succeeds, no eval.json
    _write_run(root / "model=ann,seed=1", ["seed=1", "model=ann", *common], [0] * 500, 30.0)
    # not runs: the multirun file and a directory without .hydra
    (root / "multirun.yaml").write_text("hydra: {}\n")
    (root / "stray").mkdir()
    (root / "stray" / "episodes.csv").write_text("episode,reward\n")
    return root


def _ci(a, b):
    """The 95% bootstrap interval of two values: of the 4 resamples' means (a, the mean twice, b) the 2.5% and
    97.5% points are a and b."""
    return pytest.approx(((a + b) / 2, min(a, b), max(a, b)))


def test_aggregate_synthetic_sweep(sweep_dir, capsys):
    assert aggregate_main([str(sweep_dir)]) == 0
    printed = capsys.readouterr().out.split()
    for name in ("aggregate.md", "aggregate.csv", "aggregate_curves.png"):
        assert str(sweep_dir / name) in printed
        assert (sweep_dir / name).stat().st_size > 0
    assert (sweep_dir / "aggregate_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    with open(sweep_dir / "aggregate.csv", newline="") as f:
        rows = {r["group"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"model=ann", "model=snn"}  # logger / train.progress / seed do not split groups
    snn, ann = rows["model=snn"], rows["model=ann"]

    def stat(row, m):
        return tuple(float(row[f"{m}_{k}"]) for k in ("mean", "ci95_low", "ci95_high"))

    assert snn["n_runs"] == "2" and snn["seeds"] == "0 1" and snn["overrides"] == "+sweep=default model=snn"
    assert stat(snn, "train_success_pct") == _ci(100.0, 80.0)
    assert stat(snn, "eval_success_pct") == _ci(90.0, 80.0)
    assert stat(snn, "episodes_to_90") == _ci(1090, 1590)
    assert stat(snn, "wall_time_s") == _ci(100.0, 200.0)
    assert stat(snn, "spikes_per_decision") == _ci(120.0, 90.0)
    assert stat(snn, "energy_pj_per_decision") == _ci(1000.0, 800.0)
    assert snn["train_block"] == "episodes 2001–3000" and snn["energy_estimate"] == "SNN"

    assert stat(ann, "train_success_pct") == _ci(50.0, 0.0)
    assert ann["train_block"] == "last 20%: episodes 401–500"
    assert ann["episodes_to_90_mean"] == "" and ann["episodes_to_90_n"] == "0"  # never reached
    assert stat(ann, "eval_success_pct") == (50.0, 50.0, 50.0) and ann["eval_success_pct_n"] == "1"
    assert ann["spikes_per_decision_mean"] == ""  # an ANN has no spikes
    assert stat(ann, "energy_pj_per_decision") == (5000.0, 5000.0, 5000.0) and ann["energy_estimate"] == "ANN"
    assert stat(ann, "wall_time_s") == _ci(10.0, 30.0)

    md = (sweep_dir / "aggregate.md").read_text()
    assert "| `model=ann` | 2 (0, 1) | 25.0 [0.0, 50.0] | 50.0 (1/2 seeds) | – |" in md
    assert "| `model=snn` | 2 (0, 1) | 90.0 [80.0, 100.0] | 85.0 [80.0, 90.0] | 1340 [1090, 1590] |" in md
    assert "Shared by every group: `+sweep=default`" in md
    assert "![Rolling training success per group](aggregate_curves.png)" in md
    assert md.count("| `model=snn` | ") == 3  # the group row and one row per run


def test_aggregate_errors(tmp_path, capsys):
    assert aggregate_main([str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "episodes.csv").write_text("episode,reward,steps,windows_passed,success,window_size,event\n")
    assert aggregate_main([str(tmp_path)]) == 2  # no .hydra/overrides.yaml: not a run
    assert "no runs under" in capsys.readouterr().err


def test_aggregate_skips_unreadable_runs(sweep_dir, capsys):
    bad = sweep_dir / "model=snn,seed=9"
    (bad / ".hydra").mkdir(parents=True)
    (bad / ".hydra" / "overrides.yaml").write_text("- seed=9\n- model=snn\n")
    (bad / "episodes.csv").write_text("episode,reward\n1,2\n")  # missing columns
    assert aggregate_main([str(sweep_dir)]) == 0
    assert "skipping" in capsys.readouterr().err
    with open(sweep_dir / "aggregate.csv", newline="") as f:
        assert {r["group"]: r["n_runs"] for r in csv.DictReader(f)} == {"model=ann": "2", "model=snn": "2"}


# --------------------------------------------------------------------------------------- a real tiny sweep


@pytest.mark.timeout(180)
def test_tiny_real_multirun_and_aggregate(tmp_path):
    out = tmp_path / "sweep"
    proc = run_cli(
        [
            "-m",
            "+sweep=default",
            "train.episodes=1",
            "logger=none",
            f"hydra.sweep.dir={out}",
            "seed=0",
            "model=snn,ann",
            "train.report=false",
        ],
        cwd=tmp_path,
        timeout=170,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Joblib.Parallel(n_jobs=2" in proc.stdout + proc.stderr
    runs = sorted(p.parent for p in out.rglob("episodes.csv"))
    # override_dirname subdirs, without +sweep (excluded by the sweep config) and logger
    names = [set(p.name.split(",")) for p in runs]
    for name, model in zip(names, ("ann", "snn")):
        assert {f"model={model}", "seed=0", "train.episodes=1"} <= name
        assert not any(kv.startswith(("+sweep", "logger")) for kv in name)
    for run in runs:
        cfg = OmegaConf.load(run / ".hydra" / "config.yaml")
        assert cfg.logger.group == "default" and cfg.train.progress is False and cfg.seed == 0
        assert json.loads((run / "summary.json").read_text())["episodes"] == 1
    assert aggregate_main([str(out)]) == 0
    with open(out / "aggregate.csv", newline="") as f:
        assert [r["group"] for r in csv.DictReader(f)] == ["model=ann", "model=snn"]


# 4 short paper-protocol jobs (2 at a time) that checkpoint every 2 episodes; resume=auto comes from the sweep
KILLABLE = [
    "-m",
    "+sweep=default",
    "seed=0,1",
    "model=snn,ann",
    "train.episodes=10",
    "train.checkpoint_every=2",
    "hydra.launcher.n_jobs=2",
    "logger=csv",
    "train.report=false",
    "train.eval_episodes=4",
]


def _sweep_cmd(out: Path) -> list[str]:
    return [sys.executable, "-m", "uav_snn_rl.cli.train", *_short_run_defaults([*KILLABLE, f"hydra.sweep.dir={out}"])]


def _finished(run: Path) -> bool:
    return (run / "eval.json").is_file() and (run / "checkpoints" / "final.pt").is_file()


def _kill_part_way(out: Path) -> None:
    """Start the sweep, SIGKILL its whole process group (launcher and joblib workers) once a job has finished
    and an unfinished one has a checkpoint."""
    proc = subprocess.Popen(
        _sweep_cmd(out), cwd=out.parent, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 150
    while time.time() < deadline and proc.poll() is None:
        runs = [p.parent for p in out.glob("*/episodes.csv")]
        if any(map(_finished, runs)) and any(
            (r / "checkpoints" / "last.pt").exists() and not _finished(r) for r in runs
        ):
            break
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):  # (gone already if it finished)
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _table(path: Path, sweep_dir: Path) -> list[list[str]]:
    """aggregate.csv or .md without its wall-time columns, the sweep's directory written DIR."""
    text = path.read_text().replace(str(sweep_dir), "DIR").replace(tables.sweep_name(sweep_dir), "NAME")
    if path.suffix == ".csv":
        rows = list(csv.reader(text.splitlines()))
        keep = [i for i, name in enumerate(rows[0]) if not name.startswith("wall_time")]
        return [[r[i] for i in keep] for r in rows]
    out, keep = [], None
    for line in text.splitlines():
        cells = line.split("|")
        if not line.startswith("|"):
            keep = None
        elif keep is None:  # a table's header row
            keep = [i for i, c in enumerate(cells) if "Wall time" not in c]
        out.append([cells[i] for i in keep] if keep is not None else [line])
    return out


@pytest.mark.timeout(400)
def test_a_killed_sweep_run_again_skips_finished_jobs_resumes_the_rest_and_aggregates_the_same(tmp_path):
    killed, ref = tmp_path / "killed", tmp_path / "ref"
    killed.mkdir()
    # the uninterrupted sweep runs meanwhile (2 cores: the sweeps spend much of their time importing)
    with open(tmp_path / "ref.err", "w") as err:
        uninterrupted = subprocess.Popen(_sweep_cmd(ref), cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err)
    try:
        _kill_part_way(killed)
        _run_the_killed_sweep_again(killed)
        assert uninterrupted.wait(timeout=300) == 0, (tmp_path / "ref.err").read_text()[-3000:]
    finally:
        uninterrupted.kill()
    assert aggregate_main([str(killed)]) == 0 and aggregate_main([str(ref)]) == 0
    for name in ("aggregate.csv", "aggregate.md"):
        assert _table(killed / name, killed) == _table(ref / name, ref)


def _run_the_killed_sweep_again(killed: Path) -> None:
    runs = sorted(p.parent for p in killed.glob("*/episodes.csv"))
    done = [r for r in runs if _finished(r)]
    assert done and len(done) < 4, "the sweep was not stopped part-way"
    before = {r: ((r / "episodes.csv").read_bytes(), (r / "episodes.csv").stat().st_mtime_ns) for r in done}
    # the rows a resumed job keeps: those up to its checkpoint, wall times included (a restart would redo them)
    kept = {}
    for r in runs:
        if r not in done and (r / "checkpoints" / "last.pt").exists():
            n = torch.load(r / "checkpoints" / "last.pt", weights_only=False)["episode"]
            kept[r] = (r / "episodes.csv").read_text().splitlines()[: n + 1]
    assert kept, "no unfinished job had a checkpoint"
    again = subprocess.run(_sweep_cmd(killed), cwd=killed.parent, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    for r, (data, mtime) in before.items():
        assert f"skipped (finished): {r}" in again.stdout
        assert (r / "episodes.csv").read_bytes() == data and (r / "episodes.csv").stat().st_mtime_ns == mtime
    for r, rows in kept.items():
        assert f"resuming from checkpoints/last.pt: {r}" in again.stdout
        assert (r / "episodes.csv").read_text().splitlines()[: len(rows)] == rows
    assert len([p for p in killed.glob("*/episodes.csv") if _finished(p.parent)]) == 4


def test_a_missing_slurm_launcher_is_one_line_naming_the_extra(monkeypatch):
    import importlib.util

    from uav_snn_rl.cli.train import missing_launcher

    assert missing_launcher(["-m", "+sweep=default"]) is None
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "hydra_plugins.hydra_submitit_launcher" else real(name, *a),
    )
    message = missing_launcher(["-m", "+sweep=default", "hydra/launcher=slurm"])
    assert message == 'error: hydra/launcher=slurm needs the submitit launcher: pip install "uav-snn-rl[slurm]"'


def _science(cfg) -> dict:
    return {f"{s}.{k}": v for s in ("model", "algorithm", "collector", "curriculum", "env") for k, v in cfg[s].items()}


def test_each_online_ablation_puts_back_the_papers_setting_and_nothing_else():
    online = _science(compose_hydra("experiment=online"))
    paper = _science(compose_hydra("experiment=paper"))
    preset_changes = {k for k in online if online[k] != paper[k]}
    assert preset_changes  # the preset differs from the paper protocol
    seen = set()
    for name in SWEPT["ablate_online"]["+online_ablation"]:
        ablated = _science(compose_hydra("experiment=online", f"+online_ablation={name}"))
        changed = {k for k in ablated if ablated[k] != online[k]}
        if name == "full":
            assert not changed
            continue
        assert changed and changed <= preset_changes, name
        assert all(ablated[k] == paper[k] for k in changed), name
        seen |= changed
    assert seen == preset_changes  # every change of the preset has its ablation
