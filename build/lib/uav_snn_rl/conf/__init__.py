"""The project's Hydra configs, shipped inside the package as ``uav_snn_rl.conf`` (pyproject.toml maps this
folder there), so an installed ``uav-snn-train`` finds them from any working directory."""

from pathlib import Path

CONF_DIR = str(Path(__file__).resolve().parent)
