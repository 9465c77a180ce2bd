import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
ROOT = Path(__file__).resolve().parent.parent


def _short_run_defaults(overrides):
    """Tests train for a few episodes: a small final evaluation, no compile of the env step (its one-time cost
    would dominate; tests/test_collectors.py checks the compiled path) and no flights animation (the end-to-end
    test makes one) unless a test sets them."""
    overrides = list(overrides)
    for key, value in (("train.eval_episodes", "32"), ("runtime.compile_dynamics", "false"), ("train.video", "0")):
        if not any(str(o).startswith(key + "=") for o in overrides):
            overrides.append(f"{key}={value}")
    return overrides


@pytest.fixture
def compose():
    """Compose the project's Hydra config with overrides, as the CLI would."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    import uav_snn_rl.training.config  # noqa: F401  (registers the schema, conf/config.yaml's base_config)
    from uav_snn_rl.conf import CONF_DIR

    def _compose(*overrides):
        # short runs: a small final evaluation unless a test sets its own
        overrides = _short_run_defaults(overrides)
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            return hydra_compose(config_name="config", overrides=list(overrides))

    return _compose


def run_cli(args, cwd, timeout=300):
    import subprocess

    args = _short_run_defaults(args)

    return subprocess.run(
        [sys.executable, "-m", "uav_snn_rl.cli.train", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
