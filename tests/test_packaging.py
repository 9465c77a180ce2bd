"""A real package: a non-editable install finds its configs from any directory; the metadata it declares exists."""

import shutil
import subprocess
import sys

import pytest

from tests.conftest import ROOT


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``pip install --no-deps --target DIR .`` (no build isolation: nothing is downloaded)."""
    target, src = tmp_path_factory.mktemp("site"), tmp_path_factory.mktemp("src") / "uav-snn-rl"
    # build from a copy: setuptools leaves a build/ folder beside the sources it builds
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            "outputs",
            "multirun",
            "runs",
            "build",
            "*.egg-info",
            "__pycache__",
            ".pytest_cache",
            "wandb",
        ),
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return target


def test_an_installed_package_finds_its_configs_from_another_directory(installed, tmp_path):
    code = (
        "import sys, uav_snn_rl; assert uav_snn_rl.__file__.startswith(sys.argv[1]), uav_snn_rl.__file__; "
        "from uav_snn_rl.cli.train import main; sys.argv = ['uav-snn-train', '--cfg', 'job', 'experiment=fast']; "
        "main()"
    )
    env = {"PYTHONPATH": str(installed), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-c", code, str(installed)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "experiment_name: fast" in proc.stdout and "num_envs: 256" in proc.stdout
    shipped = {
        p.relative_to(installed / "uav_snn_rl" / "conf").as_posix()
        for p in (installed / "uav_snn_rl" / "conf").rglob("*.yaml")
    }
    in_repo = {p.relative_to(ROOT / "conf").as_posix() for p in (ROOT / "conf").rglob("*.yaml")}
    assert shipped == in_repo


def test_declared_metadata_exists():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    project, tool = meta["project"], meta["tool"]["setuptools"]
    assert project["license"] == "MIT" and "MIT License" in (ROOT / "LICENSE").read_text()
    assert (ROOT / "uav_snn_rl" / "py.typed").exists() and "py.typed" in tool["package-data"]["uav_snn_rl"]
    # every package folder is listed (setuptools is given the list, so a new subpackage must be added there)
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "uav_snn_rl").rglob("__init__.py")}
    assert found | {"uav_snn_rl.conf"} == set(tool["packages"])
    for name, target in project["scripts"].items():
        module, func = target.split(":")
        assert func == "main" and module.startswith("uav_snn_rl.cli."), name
