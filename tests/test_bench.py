"""tools/bench.py's roofline: the dense-equivalent FLOP count of a fast-preset SNN frame and the fraction."""

import sys

import pytest

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import bench  # noqa: E402


def test_the_flop_count_is_three_layer2_products_per_network_and_epoch():
    # 4 epochs x 2 networks x 3 products (forward, input and weight gradient) x 2 FLOPs x T x 256 x 64
    assert bench.snn_update_flops_per_frame() == 4 * 2 * 3 * 2 * 20 * 256 * 64
    assert bench.snn_update_flops_per_frame(T=10, epochs=1) == 2 * 3 * 2 * 10 * 256 * 64


def test_the_roofline_fraction_is_throughput_over_the_measured_matmul_rate(monkeypatch):
    monkeypatch.setattr(bench, "matmul_flops_per_s", lambda seconds: 50e9)
    out = bench.roofline(train_frames_per_s=1000.0, seconds=0.0)
    assert out["host_matmul_gflops"] == 50.0
    assert out["snn_train_roofline_fraction"] == pytest.approx(1000.0 * bench.snn_update_flops_per_frame() / 50e9)


def test_the_matmul_rate_is_measured_at_small_shapes():
    assert bench.matmul_flops_per_s(0.01, T=2, batch=8) > 0


def test_the_update_fraction_is_one_update_of_16384_frames_over_the_matmul_rate(monkeypatch):
    monkeypatch.setattr(bench, "matmul_flops_per_s", lambda seconds: 50e9)
    out = bench.roofline(train_frames_per_s=1000.0, seconds=0.0, update_s=4.0)
    flops = 16384 * bench.snn_update_flops_per_frame()
    assert out["snn_update_roofline_fraction"] == pytest.approx(flops / 4.0 / 50e9)
    assert "snn_update_roofline_fraction" not in bench.roofline(1000.0, 0.0)


def test_the_paper_implementation_bench_names_a_missing_checkout(tmp_path):
    import subprocess

    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "bench_paper_impl.py"), "--paper-repo", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 2
    assert out.stderr.strip() == (
        f"error: --paper-repo {tmp_path}: no snn_ac_algo.py there "
        "(clone https://github.com/noahwalugembe/3D-UAV_bridge_drone_project)"
    )


def test_the_env_bench_yardstick_flies_the_adapters_episodes():
    """tools/bench_env.py times the gym adapter beside a plain numpy yardstick only after checking that both fly
    the same episodes (events, steps, info): that check runs here, so the yardstick cannot drift unseen."""
    import bench_env

    bench_env.check_same_task(episodes=5)


def test_the_memory_cost_is_each_variants_seconds_per_frame_over_none_median_of_interleaved_rounds(monkeypatch):
    calls = []
    rates = {"none": [100.0, 90.0, 110.0], "membrane": [80.0, 50.0, 90.0]}

    def fake(name, frames, task="paper", extra=()):
        variant = extra[0].split("=")[1]
        calls.append(variant)
        return rates[variant][sum(v == variant for v in calls) - 1]

    monkeypatch.setattr(bench, "train_frames_per_second", fake)
    out = bench.memory_cost(["membrane"], frames=16, rounds=3)
    assert calls == ["none", "membrane"] * 3  # interleaved: both see the same machine
    assert out == {
        "snn_fast_train_frames_per_s_memory_none": 100.0,
        "snn_memory_membrane_cost_per_frame_over_none": 1.25,
    }
    with pytest.raises(SystemExit, match="'none' is not a memory variant; choose from membrane, recurrent, adaptive"):
        bench.memory_cost(["none"], frames=16, rounds=1)
