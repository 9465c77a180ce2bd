"""Reporting: Wilson intervals, block tables against hand-computed figures, the reference log, the report and CLI."""

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from uav_snn_rl.cli import report as cli
from uav_snn_rl.cli.aggregate import main as aggregate_main
from uav_snn_rl.reporting import (
    BLOCKS,
    block_table,
    figures,
    format_block_markdown,
    load_reference,
    parse_reference_log,
    parse_reference_summary,
    report,
    rolling_mean,
    summary,
    wilson_interval,
    write_report,
)
from uav_snn_rl.runfiles import EPISODE_COLUMNS, run_env_spec

SHARED_LOG = Path(__file__).resolve().parents[2] / "shared" / "reference" / "reference_training_log.txt"


@pytest.mark.parametrize(
    "successes, n, expected",
    [
        (0, 10, (0.0, 0.2775)),
        (5, 10, (0.2366, 0.7634)),
        (95, 100, (0.8882, 0.9785)),
        (10, 10, (0.7225, 1.0)),
        (0, 0, (0.0, 1.0)),
    ],
)
def test_wilson_interval_known_values(successes, n, expected):
    assert wilson_interval(successes, n) == pytest.approx(expected, abs=1e-3)


def test_rolling_mean_is_trailing_and_expanding_at_the_start():
    assert rolling_mean([1, 2, 3, 4, 5], 3).tolist() == pytest.approx([1, 1.5, 2, 3, 4])
    assert rolling_mean([], 100).tolist() == []


def _row(episode, reward, steps, windows, success):
    return {
        "episode": episode,
        "reward": reward,
        "steps": steps,
        "windows_passed": windows,
        "success": success,
        "window_size": 20.0,
    }


def test_block_table_small_custom_blocks():
    rows = [
        _row(1, 10.0, 40, 3, 1),
        _row(2, -20.0, 50, 0, 0),
        _row(3, 30.0, 42, 3, 1),
        _row(4, 0.0, 44, 1, 0),
        _row(5, 60.0, 46, 3, 1),
        _row(6, 6.0, 48, 2, 0),
    ]
    table = block_table(rows, blocks=((1, 2), (3, 6), (7, 9)))
    assert table[0] == {
        "first": 1,
        "last": 2,
        "n": 2,
        "success_pct": 50.0,
        "mean_reward": -5.0,
        "mean_windows": 1.5,
        "mean_steps": 45.0,
    }
    assert table[1] == {
        "first": 3,
        "last": 6,
        "n": 4,
        "success_pct": 50.0,
        "mean_reward": 24.0,
        "mean_windows": 2.25,
        "mean_steps": 45.0,
    }
    assert table[2] == {
        "first": 7,
        "last": 9,
        "n": 0,
        "success_pct": None,
        "mean_reward": None,
        "mean_windows": None,
        "mean_steps": None,
    }
    assert summary(rows) == {
        "episodes": 6,
        "successes": 3,
        "success_rate": 0.5,
        "mean_reward": 86 / 6,
        "mean_steps": 45.0,
        "mean_windows_passed": 2.0,
    }


def test_block_table_default_blocks_on_3000_synthetic_episodes():
    # reward = e, steps = 40 + (e - 1) // 500, windows = e % 4, success when windows == 3
    rows = [_row(e, float(e), 40 + (e - 1) // 500, e % 4, int(e % 4 == 3)) for e in range(1, 3001)]
    table = block_table(rows)
    assert [(b["first"], b["last"], b["n"]) for b in table] == [(f, la, la - f + 1) for f, la in BLOCKS]
    assert [b["mean_reward"] for b in table] == pytest.approx([250.5, 750.5, 1250.5, 1750.5, 2500.5])
    assert [b["mean_steps"] for b in table] == pytest.approx([40, 41, 42, 43, 44.5])
    assert [b["mean_windows"] for b in table] == pytest.approx([1.5] * 5)
    assert [b["success_pct"] for b in table] == pytest.approx([25.0] * 5)


def test_block_markdown_layout_marks_and_empty_blocks():
    rows = [_row(e, 200.0, 46, 2, int(e % 2 == 0)) for e in range(1, 11)]
    md = format_block_markdown({"this run": block_table(rows), "reference log": block_table(load_reference())})
    lines = md.splitlines()
    assert lines[0] == "| Metric | Source | 1–500 | 501–1000 | 1001–1500 | 1501–2000 | 2001–3000 |"
    assert "| Episodes present | this run | 10/500 | 0/500 | 0/500 | 0/500 | 0/1000 |" in lines
    # 50% is inside the paper's 45-55 for block 1; 200 is inside 180-260; later blocks have no episodes
    assert "| Success rate (%) | this run | 50.0 | – | – | – | – |" in lines
    assert "| Avg. reward | paper (Table 2) | 180–260 | 300–380 | 380–440 | 440–480 | 480–490 |" in lines
    assert "| Success rate (%) | reference log | 34.0 † | 60.6 | 75.8 | 68.6 † | 71.8 † |" in lines


def test_packaged_reference_reproduces_the_paper_summary():
    s = summary(load_reference())
    assert s["episodes"] == 3000
    assert s["successes"] == 1913
    assert round(100 * s["success_rate"], 2) == 63.77
    assert round(s["mean_reward"], 2) == 304.83
    assert round(s["mean_steps"], 2) == 41.96
    assert round(s["mean_windows_passed"], 2) == 2.10


LOG_TEXT = """UAV Multi-Window Task - Full Results Log
EPISODE LOGS
------------
Episode    1   Steps:  46   Reward:   487.44   Passed Windows: 3   Success: Yes   Window Size: (60.0, 60.0)
(skip update: episode too short)
Episode    2   Steps:  49   Reward:   -45.94   Passed Windows: 0   Success: No   Window Size: (59.9, 59.9)

actor critic ppo 3000 TRAINING SUMMARY
----------------
Total episodes      : 2
Total full successes: 1
Success rate        : 50.00%
Average reward      : 220.75
Average steps/ep    : 47.50
Average windows/ep  : 1.50
Training time (s)   : 12.5
"""


def test_parse_reference_log_and_summary_inline():
    assert parse_reference_log(LOG_TEXT) == [
        {"episode": 1, "steps": 46, "reward": 487.44, "windows_passed": 3, "success": 1, "window_size": 60.0},
        {"episode": 2, "steps": 49, "reward": -45.94, "windows_passed": 0, "success": 0, "window_size": 59.9},
    ]
    assert parse_reference_summary(LOG_TEXT) == {
        "episodes": 2,
        "successes": 1,
        "success_rate": pytest.approx(0.5),
        "mean_reward": 220.75,
        "mean_steps": 47.5,
        "mean_windows_passed": 1.5,
        "training_time_s": 12.5,
    }


@pytest.mark.skipif(not SHARED_LOG.is_file(), reason="the shared reference log is not present")
def test_packaged_csv_matches_the_shared_log():
    assert parse_reference_log(SHARED_LOG) == load_reference()
    claimed = parse_reference_summary(SHARED_LOG)
    assert (claimed["episodes"], claimed["successes"]) == (3000, 1913)


def _write_run(run_dir: Path, n: int = 6) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(EPISODE_COLUMNS)
        for e in range(1, n + 1):
            ok = e % 2 == 0
            w.writerow(
                [
                    e,
                    485.0 if ok else -45.0,
                    40 + e,
                    3 if ok else 0,
                    int(ok),
                    60.0 - 0.05 * e,
                    "success" if ok else "out_of_bounds",
                    0.5 * e,
                ]
            )


def _eval_json() -> dict:
    def line(y0, ok):
        end = 100 if ok else 65
        return {
            "xyz": [[x, y0 + (50 - y0) * x / end, 50.0] for x in range(0, end + 1, 5)],
            "success": ok,
            "event": "success" if ok else "missed_window",
        }

    return {
        "policy": "snn",
        "deterministic": True,
        "episodes": 10,
        "success_rate": 0.8,
        "success_ci95": [0.49, 0.94],
        "mean_reward": 380.5,
        "mean_steps": 41.0,
        "mean_steps_success": 40.0,
        "mean_windows_passed": 2.7,
        "events": {"success": 8, "missed_window": 2},
        "window_size": 20.0,
        "time_optimal_steps": 34,
        "trajectories": [line(40 + 2 * i, i % 5 != 0) for i in range(10)],
        "spikes": {
            "actor.lif1": {
                "spikes_per_decision": 310.0,
                "firing_rate": 0.12,
                "temporal_sparsity": 0.4,
                "silent_fraction": 0.05,
            }
        },
        "energy": {"snn_pj_per_decision": 2900.0, "ann_pj_per_decision": 31000.0, "formula": "spikes * E_AC"},
        "baselines": {
            "pd": {"episodes": 10, "success_rate": 1.0, "mean_reward": 488.0, "events": {"success": 10}},
            "random": {"episodes": 10, "success_rate": 0.0, "mean_reward": -50.0, "events": {"out_of_bounds": 10}},
        },
    }


def test_write_report_short_run_with_eval(tmp_path):
    run = tmp_path / "run"
    _write_run(run)
    (run / "eval.json").write_text(json.dumps(_eval_json()))
    report = write_report(run)
    assert report == run / "report.md"
    md = report.read_text(encoding="utf-8")
    assert "| Metric | Source | 1–500 | 501–1000 | 1001–1500 | 1501–2000 | 2001–3000 |" in md
    assert "| Episodes | 6 | 3000 | 3000 |" in md
    assert "| Full successes | 3 | 1913 | 1913 |" in md
    assert "| Success rate (%) | 50.00 | 63.77 | 63.77 |" in md
    assert "| Avg. reward | 220.00 | 304.83 | 304.83 |" in md
    assert "| Avg. episode length (steps) | 43.50 | 41.96 | 41.96 |" in md
    assert "| Avg. windows passed | 1.50 | 2.10 | 2.10 |" in md
    assert "| Metric | snn | pd | random |" in md
    assert "| Success rate (%) [Wilson 95% CI] | 80.0 [49.0, 94.0] | 100.0 [72.2, 100.0] | 0.0 [0.0, 27.8] |" in md
    assert "| actor.lif1 |" in md and "| ANN / SNN | 10.69 |" in md
    figures = re.findall(r"\]\((figures/[^)]+\.png)\)", md)
    names = {Path(f).name for f in figures}
    assert names == {
        "block_reward.png",
        "block_success.png",
        "block_steps.png",
        "block_windows.png",
        "learning_curves.png",
        "window_size.png",
        "trajectories_3d.png",
    }
    for f in figures:
        assert (run / f).stat().st_size > 1000


def test_report_embeds_flights_gif_only_when_present(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "_training_figures", lambda *args: None)  # the figures are checked above
    run = tmp_path / "run"
    _write_run(run, n=3)
    assert "flights.gif" not in write_report(run).read_text(encoding="utf-8")
    (run / "flights.gif").write_bytes(b"GIF89a")
    md = write_report(run).read_text(encoding="utf-8")
    assert "## Evaluation flights\n" in md and "![Evaluation flights](flights.gif)" in md


def test_trajectory_geometry_is_the_runs_own(tmp_path, monkeypatch):
    """The 3-D plot takes planes, centre and box from the run: Hydra config, else checkpoint, else defaults."""
    from omegaconf import OmegaConf

    from uav_snn_rl.checkpoint import save_checkpoint
    from uav_snn_rl.envs import EnvSpec

    run = tmp_path / "run"
    run.mkdir()
    assert run_env_spec(run) == EnvSpec()
    save_checkpoint(run / "checkpoints" / "final.pt", {"env_config": {"box": 120.0, "window_size": 20.0}})
    assert run_env_spec(run).params.box == 120.0
    (run / ".hydra").mkdir()
    (run / ".hydra" / "config.yaml").write_text(
        OmegaConf.to_yaml(
            {
                "seed": 0,
                "env": {
                    "entry_x": 40.0,
                    "corridor_length": 15.0,
                    "window_center_y": 45.0,
                    "window_center_z": 55.0,
                    "window_size": 20.0,
                },
            }
        )
    )
    params = run_env_spec(run).params
    assert (params.planes, params.window_center_y, params.window_center_z, params.box) == (
        (40.0, 55.0, 70.0),
        45.0,
        55.0,
        100.0,
    )

    drawn = {}
    monkeypatch.setattr(figures, "draw_scene", lambda ax, p, size: drawn.update(params=p, size=size))
    monkeypatch.setattr(report, "_training_figures", lambda *args: None)
    _write_run(run, n=3)
    (run / "eval.json").write_text(json.dumps(_eval_json()))
    write_report(run)
    assert drawn == {"params": params, "size": 20.0}
    assert (run / "figures" / "trajectories_3d.png").stat().st_size > 1000


def test_aggregate_progress_and_incomplete_runs_on_stderr(tmp_path, capsys):
    for seed, files in ((0, ("eval.json", "checkpoints/final.pt")), (1, ("eval.json",)), (2, ())):
        run = tmp_path / f"seed={seed}"
        _write_run(run, n=10)
        (run / ".hydra").mkdir()
        (run / ".hydra" / "overrides.yaml").write_text(f"- seed={seed}\n")
        for name in files:
            (run / name).parent.mkdir(exist_ok=True)
            (run / name).write_text(json.dumps({"success_rate": 0.5}))
    assert aggregate_main([str(tmp_path), "--progress"]) == 0
    err = capsys.readouterr().err
    assert "reading runs" in err and "3/3" in err and "success so far: train 50.0%, eval 50.0%" in err
    incomplete = [line for line in err.splitlines() if line.startswith("incomplete run")]
    assert incomplete == [
        f"incomplete run {tmp_path / 'seed=1'}: no checkpoints/final.pt",
        f"incomplete run {tmp_path / 'seed=2'}: no eval.json, no checkpoints/final.pt",
    ]
    assert aggregate_main([str(tmp_path), "--no-progress"]) == 0
    assert "reading runs" not in capsys.readouterr().err


def test_cli_prints_the_report_path(tmp_path, capsys, monkeypatch):
    # the report itself is checked above; a stub keeps this test from drawing every figure again
    run = tmp_path / "run"
    _write_run(run, n=3)
    monkeypatch.setattr(cli, "write_report", lambda run_dir: Path(run_dir) / "report.md")
    assert cli.main([str(run)]) == 0
    assert capsys.readouterr().out.strip() == str(run / "report.md")


def test_cli_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    assert cli.main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "does not exist" in err and err.count("\n") == 1

    assert cli.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "episodes.csv" in err and err.count("\n") == 1


# ------------------------------------------------------------------------------------------ data efficiency


def test_eval_curve_is_a_step_function_of_frames(tmp_path):
    from uav_snn_rl.reporting.efficiency import eval_curve

    (tmp_path / "eval_history.csv").write_text(
        "updates,frames,train_time_s,success_rate,mean_steps_success\n1,100,1.0,0.2,40\n2,300,2.0,0.9,40\n"
    )
    c = eval_curve(tmp_path)
    got = c.at(np.array([50.0, 100.0, 299.0, 300.0, 301.0]))
    assert np.isnan(got[0]) and np.isnan(got[-1])  # before the first and after the last evaluation
    assert got[1:4].tolist() == [0.2, 0.2, 0.9]
    assert c.first_frames(0.9) == 300.0 and c.first_frames(0.95) is None
    with pytest.raises(ValueError, match="eval_every"):
        eval_curve(tmp_path / "missing")


def test_training_curve_starts_at_the_first_full_window():
    from uav_snn_rl.reporting.efficiency import training_curve

    rows = [{"steps": 10, "success": int(i % 2 == 0)} for i in range(5)]
    c = training_curve(rows, window=2)
    assert c.frames.tolist() == [20.0, 30.0, 40.0, 50.0]
    assert c.success.tolist() == [0.5, 0.5, 0.5, 0.5]
    with pytest.raises(ValueError, match="window"):
        training_curve(rows[:1], window=2)


def test_efficiency_table_reads_each_group_at_the_budgets_and_first_marks(tmp_path):
    from uav_snn_rl.reporting.efficiency import Curve, CurveGroup
    from uav_snn_rl.reporting.figures import plot_efficiency
    from uav_snn_rl.reporting.tables import efficiency_rows

    a = Curve(np.array([10e3, 20e3, 30e3]), np.array([0.5, 0.95, 1.0]))
    b = Curve(np.array([10e3, 20e3]), np.array([0.7, 0.9]))
    rows = efficiency_rows([CurveGroup("g", [a, b])], budgets=(15_000, 20_000, 30_000))
    # at 15k: 50 and 70; at 20k: 95 and 90; at 30k: b has ended, so no value; first 90%: both at 20k
    assert rows[0] == ["g", "2", "60.0 (50-70)", "92.5 (90-95)", "-", "20k, 20k", "20k, -"]
    plot_efficiency([CurveGroup("g", [a, b])], tmp_path / "e.png")
    assert (tmp_path / "e.png").stat().st_size > 0


def _write_batched_run(run_dir: Path, rates) -> None:
    """A collector=vector run: episodes, its config's collector and a periodic evaluation per update."""
    _write_run(run_dir, n=150)
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "config.yaml").write_text("collector:\n  kind: vector\n  num_envs: 256\n")
    lines = ["updates,frames,train_time_s,success_rate,mean_steps_success"]
    lines += [f"{i + 1},{(i + 1) * 16384},{(i + 1) * 2.5},{r},{40.0 if r else None}" for i, r in enumerate(rates)]
    (run_dir / "eval_history.csv").write_text("\n".join(lines) + "\n")


def test_a_batched_run_is_reported_against_frames_and_updates_not_table_2(tmp_path):
    run = tmp_path / "fast"
    _write_batched_run(run, [0.0, 0.5, 0.96, 0.995, 0.99])
    text = write_report(run).read_text()
    assert "Table 2" not in text.replace("The paper's Table 2 blocks", "") and "outside the paper" not in text
    assert "| first at or above 95% | 3 | 49,152 | 7.5 | 96.0 |" in text
    assert "| last | 5 | 81,920 | 12.5 | 99.0 |" in text and "Lowest after the first 99%: 99.0%." in text
    assert "| reference log (paper's run, SNN; training success) | 1 |" in text
    for name in ("eval_history.png", "data_efficiency.png", "learning_curves.png"):
        assert f"figures/{name}" in text and (run / "figures" / name).stat().st_size > 0
    assert not (run / "figures" / "block_success.png").exists()
    # the one-episode protocol's report keeps its blocks; a run may say how it collected
    assert "Table 2" in write_report(run, collector="episode").read_text()
    assert "150 training episodes from `episodes.csv`, 81,920 frames in 5 PPO updates;" in text  # the history's


def test_a_batched_report_counts_the_imitation_rounds_and_updates_as_the_summary_did(tmp_path):
    import json

    run = tmp_path / "quad"
    _write_batched_run(run, [0.999, 0.996, 0.998])
    summary = {"frames": 135168, "updates": 2, "imitation": {"rounds": 4, "frames": 102400}, "wall_time_s": 52.1}
    (run / "summary.json").write_text(json.dumps(summary))
    text = write_report(run).read_text()
    want = "135,168 frames: 4 imitation rounds (102,400 frames), then 2 PPO updates;"
    assert f"150 training episodes from `episodes.csv`, {want}" in text


def test_the_printed_summary_of_a_batched_run_gives_its_evaluations(tmp_path, capsys):
    from uav_snn_rl.cli.train import print_summary

    run = tmp_path / "fast"
    _write_batched_run(run, [0.0, 0.93, 0.991])
    s = {"episodes": 0, "wall_time_s": 1.0, "blocks": [{"first": 1, "last": 500, "n": 150}]}
    print_summary(s, str(run), "vector")
    out = capsys.readouterr().out
    assert "episodes    1-500" not in out
    assert "first 90% evaluation: 93.0% at update 2, 32,768 frames, 5 s" in out
    assert "first 99% evaluation: 99.1% at update 3" in out and "last evaluation     : 99.1%" in out


def test_the_printed_summary_says_how_a_frame_budget_was_rounded(tmp_path, capsys):
    """A frame budget ends with the batch that reaches it: the summary gives the frames run and the budget."""
    from uav_snn_rl.cli.train import print_summary

    run = tmp_path / "quad"
    _write_batched_run(run, [0.5])
    imitation = {"rounds": 4, "frames": 102400}
    summary = {"episodes": 0, "wall_time_s": 1.0, "frames": 135168, "updates": 2, "imitation": imitation}
    print_summary(summary, str(run), "vector", 120000)
    out = capsys.readouterr().out
    assert "  updates             : 2 PPO updates, after 4 imitation rounds (102,400 frames)\n" in out
    assert (
        "frames              : 135,168  (train.max_frames=120,000: a run stops with the batch that reaches it)" in out
    )
    print_summary({"episodes": 0, "wall_time_s": 1.0, "frames": 131072}, str(run), "vector", 131072)
    assert "frames              : 131,072\n" in capsys.readouterr().out


# ------------------------------------------------------------------------------ intervals over seeds (issue 40, 6)


def test_the_bootstrap_interval_stays_inside_the_values_range():
    """The cases the Student-t interval left the range in ("52.9% [-6.9, 112.8]", spikes "97.1 [-145.7, 339.9]"),
    seed counts on both paths (exact n <= 6, sampled above), and skewed draws: always within [min, max]."""
    from uav_snn_rl.reporting.stats import mean_ci

    rng = np.random.default_rng(1)
    cases = [[0.0, 100.0, 100.0, 0.0, 64.5], [0.0, 0.0, 485.5, 0.0, 0.0], [100.0, 99.9]]
    cases += [list(rng.exponential(50.0, size=n)) for n in (2, 3, 5, 6, 7, 12, 30)]
    for xs in cases:
        s = mean_ci(xs)
        assert min(xs) <= s["low"] <= s["mean"] <= s["high"] <= max(xs), (xs, s)
        assert s == mean_ci(xs)  # deterministic, the sampled path too
    success = mean_ci([0.0, 100.0, 100.0, 0.0, 64.5])
    assert 0 <= success["low"] < success["high"] <= 100


def test_the_bootstrap_interval_of_one_value_is_the_value():
    from uav_snn_rl.reporting.stats import mean_ci

    assert mean_ci([52.9]) == {"mean": 52.9, "low": 52.9, "high": 52.9, "n": 1}
    assert mean_ci([None, 3.0, None]) == {"mean": 3.0, "low": 3.0, "high": 3.0, "n": 1}
    assert mean_ci([4.0, 4.0, 4.0]) == {"mean": 4.0, "low": 4.0, "high": 4.0, "n": 3}


def test_the_exact_bootstrap_by_hand():
    """[0, 0, 0, 1]: each of the 4^4 = 256 resamples draws the 1 k ~ Binomial(4, 1/4) times, mean k/4; P(k <= 0) =
    81/256 = 0.316 >= 0.025, so the 2.5% point is 0; P(k <= 2) = 243/256 = 0.949 < 0.975 <= P(k <= 3) = 255/256,
    so the 97.5% point is 3/4. [1, 2, 3]: P(all 1) = 1/27 = 0.037 >= 0.025 and P(mean < 3) = 26/27 < 0.975: [1, 3]."""
    from uav_snn_rl.reporting.stats import bootstrap_means, mean_ci

    means = bootstrap_means([0.0, 0.0, 0.0, 1.0])
    assert means.shape == (256,)
    counts = {k: int(np.isclose(means, k / 4).sum()) for k in range(5)}
    assert counts == {0: 81, 1: 108, 2: 54, 3: 12, 4: 1}
    assert mean_ci([0.0, 0.0, 0.0, 1.0]) == {"mean": 0.25, "low": 0.0, "high": 0.75, "n": 4}
    assert mean_ci([1.0, 2.0, 3.0]) == {"mean": 2.0, "low": 1.0, "high": 3.0, "n": 3}
    assert bootstrap_means(list(range(7))).shape == (10_000,)  # above 6 values: the fixed-seed sample


def test_the_aggregate_table_names_its_interval(tmp_path):
    from uav_snn_rl.reporting.stats import INTERVAL_METHOD
    from uav_snn_rl.reporting.tables import _intro_lines

    text = "\n".join(_intro_lines(tmp_path, [], []))
    assert INTERVAL_METHOD in text and "bootstrap" in INTERVAL_METHOD and "Student" not in text


def test_the_env_of_a_run_keeps_its_level_and_body(tmp_path):
    """A run's env for its figures is the EnvSpec of its records: a level's run and a quadrotor's keep both."""
    import dataclasses

    from omegaconf import OmegaConf

    from uav_snn_rl.envs import EnvSpec, task_from

    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    level = dataclasses.asdict(task_from("offsets"))
    config = {"seed": 0, "body": "quadrotor", "env": {"window_size": 20.0}, "task": level}
    (run / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(config))
    assert run_env_spec(run) == EnvSpec(task="offsets", body="quadrotor")
