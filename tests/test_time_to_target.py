"""uav-snn-aggregate --time-to-target reads a run's own eval log: first hits of 90/95/99%, the lowest after 99%;
--data-efficiency sets runs' success against frames."""

import json
import subprocess
import sys
from pathlib import Path

AGGREGATE = [sys.executable, "-m", "uav_snn_rl.cli.aggregate"]


def write_run(path: Path, rates, with_eval=True) -> Path:
    path.mkdir()
    lines = ["updates,frames,train_time_s,success_rate,mean_steps_success"]
    lines += [f"{i + 1},{(i + 1) * 1000},{(i + 1) * 2.5},{r},40.0" for i, r in enumerate(rates)]
    (path / "eval_history.csv").write_text("\n".join(lines) + "\n")
    if with_eval:
        (path / "eval.json").write_text(json.dumps({"success_rate": 0.997, "mean_steps_success": 38.04}))
    return path


def test_first_hits_lowest_after_99_and_final_eval(tmp_path):
    a = write_run(tmp_path / "a", [0.5, 0.93, 0.991, 0.985, 0.999])
    b = write_run(tmp_path / "b", [0.2, 0.91], with_eval=False)
    out = subprocess.run(
        [*AGGREGATE, "--time-to-target", str(a), str(b), "--plot", str(tmp_path / "c.png")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    row_a = next(line for line in out.splitlines() if line.startswith("| a |"))
    assert row_a == ("| a | 2k / 5.0 s | 3k / 7.5 s | 3k / 7.5 s | 98.5% | 99.9% (5k, 12 s) | 99.7% | 38.0 steps |")
    row_b = next(line for line in out.splitlines() if line.startswith("| b |"))
    assert "not reached | not reached | - |" in row_b and row_b.endswith("| - | - |")
    assert (tmp_path / "c.png").stat().st_size > 0


def test_missing_history_is_a_clear_error(tmp_path):
    bad = subprocess.run([*AGGREGATE, "--time-to-target", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode != 0 and "eval_history.csv not found" in bad.stderr and "Traceback" not in bad.stderr


def test_data_efficiency_table_and_bad_input(tmp_path):
    write_run(tmp_path / "s0", [0.5, 0.93, 0.991])
    write_run(tmp_path / "s1", [0.7, 0.95, 0.97, 0.99])
    args = [*AGGREGATE, "--data-efficiency", "--reference", "--budgets", "1000,2000,4000", "--out", str(tmp_path / "e")]
    out = subprocess.run([*args, "--group", f"online SNN={tmp_path}/s*"], capture_output=True, text=True, check=True)
    row = next(line for line in out.stdout.splitlines() if line.startswith("| online SNN |"))
    # at 1k: 50 and 70; at 2k: 93 and 95; at 4k: s0 has ended (3k frames); first 90%: 2k both; first 95%: 3k, 2k
    assert row == "| online SNN | 2 | 60.0 (50-70) | 94.0 (93-95) | - | 2k, 2k | 3k, 2k |"
    assert any(line.startswith("| reference log") for line in out.stdout.splitlines())
    assert (tmp_path / "e.png").stat().st_size > 0 and (tmp_path / "e.md").read_text() in out.stdout
    bad = subprocess.run([*args, "--group", f"x={tmp_path}/nothing"], capture_output=True, text=True)
    assert bad.returncode != 0 and "eval_every" in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run([*args, "--group", "no-label"], capture_output=True, text=True)
    assert bad.returncode != 0 and "LABEL=DIR" in bad.stderr
