"""The flight profile (uav-snn-aggregate --flight-profile): per-step thrust and speed of a deterministic policy."""

import pytest
import torch
from omegaconf import OmegaConf

from uav_snn_rl.checkpoint import save_checkpoint
from uav_snn_rl.cli.aggregate import main as aggregate_main
from uav_snn_rl.envs import EnvSpec, task_params
from uav_snn_rl.evaluation.flight_profile import flight_profile
from uav_snn_rl.models import make_actor
from uav_snn_rl.training.config import EnvConfig


class FullThrust(torch.nn.Module):
    """A stand-in actor: full thrust on x, nothing laterally (a huge raw action saturates the env's tanh)."""

    def forward(self, td):
        n = td.batch_size[0]
        td["action"] = torch.tensor([50.0, 0.0, 0.0]).expand(n, 3).clone()
        td["scale"] = torch.full((n, 3), 0.25)
        return td


def test_full_thrust_profile_matches_the_dynamics():
    params = task_params(OmegaConf.structured(EnvConfig))
    prof = flight_profile(FullThrust(), EnvSpec(params=params), episodes=16, seed=0)
    rows = prof["rows"]
    assert rows[0]["flying"] == 16 and all(r["a_x"] == pytest.approx(0.7) for r in rows)
    assert rows[0]["std_x"] == pytest.approx(0.25)
    # v' = v + 0.7 * 0.5 per step from ~0 until v_max = 3: 95% of it (2.85) after 9 steps
    for r in rows[:8]:
        assert r["v_x"] == pytest.approx(0.35 * r["step"], abs=0.35)
    assert prof["steps_to_95pct_vmax"] == pytest.approx(9.0, abs=1.0)
    # flying straight at full thrust from near the centre passes the three windows at about the bound
    assert prof["success_rate"] > 0.5 and 37 <= prof["mean_steps_success"] <= 39


def test_cli_reads_a_checkpoint_and_rejects_bad_input(tmp_path, capsys):
    actor = make_actor(OmegaConf.create({"name": "snn", "head_reset": "none"}))
    ckpt = tmp_path / "a.pt"
    save_checkpoint(
        ckpt,
        {
            "model_config": {"name": "snn", "head_reset": "none"},
            "env_config": OmegaConf.to_container(OmegaConf.structured(EnvConfig)),
            "actor": actor.state_dict(),
        },
    )
    assert aggregate_main(["--flight-profile", str(ckpt), "--episodes", "8", "--every", "4", "--steps", "9"]) == 0
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if line.startswith("| ") and not line.startswith("| step")]
    assert [line.split("|")[1].strip() for line in table] == ["0", "4", "8"]
    assert "a_x <= 0.7, v_x <= 3" in out and "success " in out
    assert aggregate_main(["--flight-profile", str(tmp_path / "missing.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert aggregate_main(["--flight-profile", str(ckpt), "--every", "0"]) == 2
