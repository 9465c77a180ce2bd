"""Nothing rots unseen: every entry point of pyproject.toml and every script in tools/ answers ``--help``, and
each table of ``uav-snn-aggregate`` runs on a tiny real input (a sweep of fake run directories)."""

import json
import subprocess
import sys

import pytest
import tomllib

from tests.conftest import ROOT
from uav_snn_rl.cli.aggregate import TABLES
from uav_snn_rl.cli.aggregate import main as aggregate_main
from uav_snn_rl.runfiles import EPISODE_COLUMNS

SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
TOOLS = sorted((ROOT / "tools").glob("*.py"))


def _run(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=600, **kw)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_entry_point_answers_help(name, tmp_path):
    module, function = SCRIPTS[name].split(":")
    code = f"import sys; sys.argv = [{name!r}, '--help']; from {module} import {function}; sys.exit({function}())"
    out = _run(["-c", code], cwd=tmp_path)  # elsewhere than the repository: Hydra finds its packaged conf
    assert out.returncode == 0, out.stderr
    assert name in out.stdout or "Powered by Hydra" in out.stdout


@pytest.mark.parametrize("tool", TOOLS, ids=lambda p: p.name)
def test_every_tool_answers_help(tool):
    out = _run([str(tool), "--help"], cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage:")


def test_the_aggregate_help_names_every_table():
    out = _run(["-m", "uav_snn_rl.cli.aggregate", "--help"]).stdout
    for name in TABLES:
        assert "--" + name.replace("_", "-") in out


def _fake_run(path, seed: int, success: float) -> None:
    """A finished fast-preset run: episodes, overrides, a periodic evaluation per update, eval.json."""
    (path / ".hydra").mkdir(parents=True)
    (path / ".hydra" / "overrides.yaml").write_text(f"- experiment=fast\n- seed={seed}\n")
    rows = [",".join(EPISODE_COLUMNS)]
    rows += [f"{e},400.0,40,3,{int(e % 10 != 0)},20.0,{'success' if e % 10 else 'timeout'},{e}" for e in range(1, 121)]
    (path / "episodes.csv").write_text("\n".join(rows) + "\n")
    history = ["updates,frames,train_time_s,success_rate,mean_steps_success", "1,16384,2.0,0.5,40.0"]
    history.append(f"2,32768,4.0,{success},39.0")
    (path / "eval_history.csv").write_text("\n".join(history) + "\n")
    pd = {"success_rate": 1.0, "mean_steps_success": 37.7}
    result = {"success_rate": success, "events": {"success": 990, "timeout": 10}, "mean_steps_success": 39.0}
    result.update(baselines={"pd": pd, "random": {"success_rate": 0.0}}, energy={"snn_pj_per_decision": 12070.0})
    (path / "eval.json").write_text(json.dumps(result))
    (path / "summary.json").write_text(json.dumps({"wall_time_s": 60.0}))


@pytest.fixture
def sweep(tmp_path):
    for seed, success in ((0, 0.99), (1, 0.96)):
        _fake_run(tmp_path / "sweep" / f"model=snn,seed={seed}", seed, success)
    return tmp_path / "sweep"


def _table_args(table: str, sweep) -> list[str]:
    runs = [str(p) for p in sorted(sweep.iterdir())]
    return {
        "sweep": [str(sweep), "--no-progress"],
        "task-table": ["--task-table", str(sweep)],
        "online-targets": ["--online-targets", str(sweep)],
        "time-to-target": ["--time-to-target", *runs],
        "data-efficiency": ["--data-efficiency", "--group", f"snn={sweep}/model=snn*", "--out", str(sweep / "e")]
        + ["--budgets", "16384,32768"],
    }[table]


@pytest.mark.parametrize(
    "table, expected",
    [
        ("sweep", "aggregate.md"),
        ("task-table", "| paper | 100.0% | - | 97.5% [96.0, 99.0] | - | 33k / 4 s, 33k / 4 s |"),
        ("online-targets", "| `all runs` | 0 | 87.5% no | 99.0% yes | 90.0% yes | 90.0% yes | no |"),
        ("time-to-target", "| model=snn,seed=1 | 33k / 4.0 s | 33k / 4.0 s | not reached | - | 96.0% (33k, 4 s) |"),
        ("data-efficiency", "| snn | 2 | 50.0 (50-50) | 97.5 (96-99) |"),
    ],
)
def test_each_table_runs_on_a_tiny_sweep(sweep, table, expected, capsys):
    assert aggregate_main(_table_args(table, sweep)) == 0
    out = capsys.readouterr().out
    assert expected in out, out


def test_the_deploy_table_reads_a_deployment_evaluation(tmp_path, capsys):
    row = {"policy": "norse float32", "success_rate": 1.0, "success_ci95": [0.996, 1.0], "mean_steps": 38.36}
    row.update(mean_steps_success=38.36, max_action_diff=0.011, mean_action_diff=3.2e-7, spike_flips=[6, 9])
    row.update(spikes={"layer1": {"spikes_per_decision": 84.02}, "layer2": {"spikes_per_decision": 30.22}})
    row.update(energy={"snn_synops": 5558.4, "snn_pj_per_decision": 12070.0}, runtime_synops_per_decision=5558.4)
    run = {"checkpoint": "final.pt", "task": "paper", "metadata": {"head_reset": "none"}, "rows": [row]}
    (tmp_path / "eval.json").write_text(json.dumps(run))
    assert aggregate_main(["--deploy-table", str(tmp_path)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "| paper, LI head | norse float32 | 100.0% [99.6, 100.0] | 38.36 | 38.36 | 1.1e-02 / 3.2e-07 | "
        "84.02 / 30.22 | 6 / 9 | 5558.4 / 5558.4 | 12.07 nJ |"
    )


def test_a_table_with_bad_input_is_one_line(tmp_path, capsys):
    assert aggregate_main(["--deploy-table", str(tmp_path)]) == 2
    assert aggregate_main(["--task-table", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error: ") for line in err)
    with pytest.raises(SystemExit):  # argparse: the table needs its inputs
        aggregate_main(["--time-to-target"])


def test_qat_with_a_missing_checkpoint_is_one_line(tmp_path, capsys):
    from uav_snn_rl.cli.qat import main as qat_main

    assert qat_main([str(tmp_path / "missing.pt"), str(tmp_path / "out.pt"), "--rounds", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "missing.pt" in err[0]
    assert not (tmp_path / "out.pt").exists()


def test_the_task_table_gives_a_quadrotor_run_its_flight_time_and_spikes(tmp_path, capsys):
    """Steps are decisions: the quadrotor decides every 0.04 s (the paper's point mass every 0.5 s); spikes sum
    the layers."""
    run = tmp_path / "quad" / "model=snn,seed=0,task=paper"
    _fake_run(run, 0, 0.99)
    ev = json.loads((run / "eval.json").read_text())
    ev.update(body="quadrotor", task="paper", spikes={"layer1": {"spikes_per_decision": 300.0}, "time_base": "1 ms"})
    ev["spikes"]["layer2"] = {"spikes_per_decision": 50.5}
    ev["baselines"]["pd"]["mean_steps_success"] = 100.0
    (run / "eval.json").write_text(json.dumps(ev))
    _fake_run(tmp_path / "quad" / "model=ann,seed=0,task=paper", 0, 0.98)
    assert aggregate_main(["--task-table", str(tmp_path / "quad")]) == 0
    out = capsys.readouterr().out
    assert (
        "| paper SNN seed 0 | 99.0% | - | success 990, timeout 10 | 39.0 | 1.56 | 350 | 12.1 nJ | 100.0 (4.00) |" in out
    )
    assert (
        "| paper ANN seed 0 | 98.0% | - | success 990, timeout 10 | 39.0 | 19.50 | - | 12.1 nJ | 37.7 (18.85) |" in out
    )


def _settings(help_text: str) -> list[str]:
    return [ln for ln in help_text.split("== Settings", 1)[1].splitlines()[1:] if ln.startswith("  ")]


def test_the_eval_help_shows_the_groups_it_reads_and_every_settings_documentation():
    out = _run(["-m", "uav_snn_rl.cli.evaluate", "--help", "episodes=64"], cwd=ROOT)
    assert out.returncode == 0, out.stderr
    groups = out.stdout.split("== Config groups", 1)[1].split("== Settings", 1)[0]
    assert "  task: corridor, full, offsets, paper, shapes, wind" in groups
    assert not any(f"  {g}:" in groups for g in ("model", "experiment", "sweep", "algorithm", "collector"))
    settings = _settings(out.stdout)
    assert "  episodes=64  # episodes, all run at once in one batched env" in settings
    assert settings and all("  # " in ln for ln in settings), [ln for ln in settings if "  # " not in ln]


def test_the_train_help_gives_every_setting_its_value_and_documentation():
    out = _run(["-m", "uav_snn_rl.cli.train", "--help", "experiment=fast", "algorithm.epochs=4"], cwd=ROOT)
    assert out.returncode == 0, out.stderr
    settings = _settings(out.stdout)
    assert "  algorithm.epochs=4  # PPO epochs per update" in settings
    assert any(ln.startswith("  collector.kind=vector  # ") for ln in settings)  # the preset's value
    assert all("  # " in ln for ln in settings), [ln for ln in settings if "  # " not in ln]
