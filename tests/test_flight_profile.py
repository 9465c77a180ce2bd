"""tools/flight_profile.py: per-step thrust and speed of a deterministic policy, from a checkpoint."""

import sys

import pytest
import torch
from omegaconf import OmegaConf

from tests.conftest import ROOT
from uav_snn_rl.checkpoint import save_checkpoint
from uav_snn_rl.envs import task_params
from uav_snn_rl.models import make_actor
from uav_snn_rl.training.config import EnvConfig

sys.path.insert(0, str(ROOT / "tools"))
import flight_profile as fp  # noqa: E402


class FullThrust(torch.nn.Module):
    """A stand-in actor: full thrust on x, nothing laterally (a huge raw action saturates the env's tanh)."""

    def forward(self, td):
        n = td.batch_size[0]
        td["action"] = torch.tensor([50.0, 0.0, 0.0]).expand(n, 3).clone()
        td["scale"] = torch.full((n, 3), 0.25)
        return td


def test_full_thrust_profile_matches_the_dynamics():
    params = task_params(OmegaConf.structured(EnvConfig))
    prof = fp.flight_profile(FullThrust(), params, episodes=16, seed=0)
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
    fp.main([str(ckpt), "--episodes", "8", "--every", "4", "--steps", "9"])
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if line.startswith("| ") and not line.startswith("| step")]
    assert [line.split("|")[1].strip() for line in table] == ["0", "4", "8"]
    assert "a_x <= 0.7, v_x <= 3" in out and "success " in out
    with pytest.raises(SystemExit, match="does not exist"):
        fp.main([str(tmp_path / "missing.pt")])
    with pytest.raises(SystemExit):
        fp.main([str(ckpt), "--every", "0"])
