"""The project's Hydra configs, shipped inside the package as ``uav_snn_rl.conf`` (pyproject.toml maps this
folder there), so an installed ``uav-snn-train`` finds them from any working directory."""

from pathlib import Path

CONF_DIR = str(Path(__file__).resolve().parent)

TASK_LEVELS = ("paper", "offsets", "shapes", "corridor", "wind", "full")  # conf/task/*.yaml


def load_task_yaml(name: str) -> dict:
    """The level ``name`` of ``conf/task/`` as a plain dict (what ``task=NAME`` composes, without Hydra)."""
    from omegaconf import OmegaConf

    path = Path(CONF_DIR) / "task" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"task={name!r} is unknown: the levels are {', '.join(TASK_LEVELS)}")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}
