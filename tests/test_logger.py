"""W&B modes: offline by default, online only with a key (refused in one line before any work), never a
traceback from wandb itself."""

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
