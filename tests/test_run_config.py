"""The run's configuration and logging: W&B modes (offline by default, online only with a key, refused in one
line before any work), keys the schema does not know (refused even when added with `+`)."""

import pytest

from uav_snn_rl.training.logging import check_wandb_mode


def test_offline_and_disabled_need_nothing(tmp_path):
    for mode in ("offline", "disabled"):
        check_wandb_mode(mode, environ={}, netrc_path=str(tmp_path / "none"))


def test_online_without_a_key_is_refused_in_one_line_naming_the_fix(tmp_path):
    with pytest.raises(ValueError) as err:
        check_wandb_mode("online", environ={}, netrc_path=str(tmp_path / "missing-netrc"))
    message = str(err.value)
    assert message.startswith("logger.mode=online is invalid") and "\n" not in message
    assert "WANDB_API_KEY" in message and "wandb sync" in message


def test_online_with_a_key_or_a_login_passes(tmp_path):
    check_wandb_mode("online", environ={"WANDB_API_KEY": "x" * 40}, netrc_path=str(tmp_path / "none"))
    netrc = tmp_path / "netrc"
    netrc.write_text("machine api.wandb.ai\n  login user\n  password " + "y" * 40 + "\n")
    netrc.chmod(0o600)
    check_wandb_mode("online", environ={}, netrc_path=str(netrc))
    with pytest.raises(ValueError):  # a login for another host is no key for this one
        check_wandb_mode("online", environ={"WANDB_BASE_URL": "https://wandb.example.org"}, netrc_path=str(netrc))


def test_an_unknown_mode_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"^logger.mode='onlin' is invalid: must be one of offline, online, disabled$"):
        check_wandb_mode("onlin", environ={})


def test_the_config_refuses_online_without_a_key_before_any_work(compose, monkeypatch, tmp_path):
    from uav_snn_rl.training.config import validate

    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc
    monkeypatch.delenv("NETRC", raising=False)
    with pytest.raises(ValueError, match="^logger.mode=online is invalid without a W&B API key"):
        validate(compose("logger.mode=online"))


def test_a_key_the_schema_does_not_know_is_refused_even_with_plus(compose):
    from uav_snn_rl.training.config import ConfigError, validate

    typo = r"^algorithm.actr_lr is not a config key .*did you mean algorithm.actor_lr\?$"
    with pytest.raises(ConfigError, match=typo):
        validate(compose("+algorithm.actr_lr=1e-3"))
    with pytest.raises(ConfigError, match=r"^nonsense is not a config key"):
        validate(compose("+nonsense=1"))
    validate(compose("experiment=quadrotor", "+sweep=quadrotor"))  # a sweep's @package _global_ keys are known


def test_imitation_shows_progress_from_its_first_second(compose, tmp_path, capsys):
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose(
        "experiment=quadrotor",
        "task=paper",
        "imitation.rounds=2",
        "imitation.steps=4",
        "collector.num_envs=8",
        "collector.frames_per_batch=64",
        "algorithm.minibatch_size=32",
        "train.max_frames=128",
        "train.eval_every=0",
        "train.final_eval=false",
        "train.report=false",
        "train.progress=false",
        "logger=none",
    )
    Trainer(cfg, str(tmp_path)).run()
    err = capsys.readouterr().err.splitlines()
    assert err[:3] == ["[imitation] 0/2 rounds", "[imitation] 1/2 rounds", "[imitation] 2/2 rounds"]


def test_json_run_files_are_whole_or_as_before(tmp_path):
    """eval.json and summary.json are written to a temporary file and renamed: a kill mid-write leaves the old
    file (or none), never a truncated one that a resumed sweep would take for a finished run's."""
    from uav_snn_rl.runfiles import write_json

    path = tmp_path / "eval.json"
    write_json(path, {"success_rate": 0.5})
    with pytest.raises(TypeError):
        write_json(path, {"success_rate": object()})  # fails while serialising: nothing replaced
    assert path.read_text() == '{\n "success_rate": 0.5\n}'
    assert [p.name for p in tmp_path.iterdir()] == ["eval.json"]
