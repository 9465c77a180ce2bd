"""One device switch (env.device) without a GPU: what can be checked on the CPU and on the ``meta`` device.

The meta device computes shapes and devices, no values, so every op that runs there is an op that would run on
another device; anything that silently made a CPU tensor would fail to mix with it. What needs a real GPU is
listed in docs/performance.md ("Any device").
"""

import importlib

import torch
from tensordict import TensorDict

from uav_snn_rl.envs import EnvSpec
from uav_snn_rl.envs import dynamics as D
from uav_snn_rl.envs import spec as spec_module
from uav_snn_rl.envs.torchrl_env import transition
from uav_snn_rl.models import make_agent
from uav_snn_rl.training.trainer import build, check_devices

META = torch.device("meta")
evaluate_module = importlib.import_module("uav_snn_rl.evaluation.evaluate")  # the module, not its function


class _Seen(Exception):
    pass


def test_the_env_transition_runs_on_any_device():
    params = D.TaskParams()
    state = D.start_state(torch.full((4, 2), 20.0, device=META), torch.zeros(4, 5, device=META), params)
    new_state, reward, out = transition(state, torch.zeros(4, device=META), torch.zeros(4, 3, device=META), params)
    assert {v.device for v in (*new_state, reward, *out.values())} == {META}
    assert out["state"].shape == (4, 6) and out["done"].shape == (4, 1)


def test_the_spiking_networks_train_off_the_cpu_through_torch_ops():
    """Off the CPU the native kernels do not apply (they take CPU tensors): the bodies run the torch loop,
    forward and backward, and everything they make stays on the parameters' device."""
    agent = make_agent(None)
    agent.actor.to(META)
    agent.critic.to(META)
    obs = torch.zeros(5, 6, device=META)
    loc, scale, spikes = agent.head(obs)
    value = agent.critic(TensorDict({"observation": obs}, [5]))["state_value"]
    (loc.sum() + scale.sum() + value.sum()).backward()
    assert {t.device for t in (loc, scale, spikes, value)} == {META}
    assert {p.grad.device for p in (*agent.actor.parameters(), *agent.critic.parameters())} == {META}


def test_the_ppo_loss_runs_where_its_batch_and_networks_are(compose):
    parts = build(compose("experiment=fast", "collector.num_envs=4"))
    with torch.no_grad():
        batch = parts.env.rollout(5, parts.actor)
        parts.returns(batch)
    parts.actor.to(META)
    parts.critic.to(META)
    out = parts.loss(batch.reshape(-1).to(META))
    (out["loss_objective"] + out["loss_critic"]).backward()
    assert {out[k].device for k in ("loss_objective", "loss_critic", "kl_approx", "clip_fraction")} == {META}


def test_build_puts_everything_on_env_device_and_check_devices_names_what_is_not(compose):
    parts = build(compose("experiment=fast", "collector.num_envs=4"))
    check_devices(parts, "cpu")  # build itself ran it
    parts.critic.to(META)
    try:
        check_devices(parts, "cpu")
    except RuntimeError as exc:
        assert str(exc).startswith("env.device=cpu but critic.") and "(meta)" in str(exc)
    else:
        raise AssertionError("a critic left on another device passed the check")


def test_evaluation_flies_on_the_actor_device(monkeypatch):
    """The evaluation env is built where the actor's parameters are (no second switch to forget)."""
    seen = []

    def build_env(num_envs, window_size, seed, device, task, ranges, **overrides):
        seen.append(device)
        raise _Seen  # the device is all this test needs

    monkeypatch.setattr(spec_module, "build_env", build_env)  # what EnvSpec.make_env builds with
    actor = make_agent(None).actor
    for device in ("cpu", META):
        actor.to(device)
        try:
            evaluate_module.evaluate("learned", EnvSpec(), episodes=2, actor=actor)
        except _Seen:
            pass
    assert seen == [torch.device("cpu"), META]


def test_a_device_this_machine_lacks_is_one_line_before_any_work():
    from uav_snn_rl.runtime import device_problem

    assert device_problem("cpu") is None
    assert "torch device name" in device_problem("gpu0")
    if not torch.cuda.is_available():
        assert "torch.cuda.is_available() is False" in device_problem("cuda")
    assert device_problem("meta") == "cpu, cuda[:N] or mps"


def test_training_and_evaluation_refuse_an_unusable_device(compose):
    import pytest
    from omegaconf import OmegaConf

    from uav_snn_rl.cli.evaluate import EvalConfig, run_eval
    from uav_snn_rl.training.config import ConfigError, validate

    with pytest.raises(ConfigError, match=r"env.device='gpu0' is invalid: must be a torch device name"):
        validate(compose("env.device=gpu0"))
    with pytest.raises(ValueError, match=r"device='gpu0' is invalid: must be a torch device name"):
        run_eval(OmegaConf.structured(EvalConfig(policy="pd", device="gpu0", progress=False)), "/nonexistent/never")


def test_the_running_advantage_moments_are_checked_with_the_rest(compose):
    parts = build(compose("experiment=online"))
    check_devices(parts, "cpu")
    parts.returns.norm.to(META)
    try:
        check_devices(parts, "cpu")
    except RuntimeError as exc:
        assert "returns.norm.mean (meta)" in str(exc)
    else:
        raise AssertionError("running moments left on another device passed the check")
