"""One frozen EnvSpec (issue 37, point 2): built once from the config or a checkpoint, checked in its constructor,
the env it builds the one make_env builds; every command runs on a paper, a level and a quadrotor checkpoint, and
an evaluation's override of the level, its ranges or the body applies or is refused in one line naming the key."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest
import torch

from tests.conftest import _short_run_defaults
from uav_snn_rl.envs import EnvSpec, TaskParams, make_env
from uav_snn_rl.envs.refusals import refuse

# a tiny batched run: one PPO update of 64 frames, a final evaluation of 8 episodes
TINY = (
    "collector.num_envs=8",
    "collector.frames_per_batch=64",
    "algorithm.minibatch_size=32",
    "train.max_frames=64",
    "train.eval_every=0",
    "train.eval_episodes=8",
    "logger=none",
    "train.progress=false",
    "train.report=false",
)
KINDS = {
    "paper": ("experiment=fast", *TINY),
    "offsets": ("experiment=fast", *TINY, "task=offsets"),
    # the quadrotor preset imitates its reference first: one round of 4 steps (32 frames), then one update
    "quadrotor": (
        "experiment=quadrotor",
        *TINY,
        "task=paper",
        "imitation.rounds=1",
        "imitation.steps=4",
        "imitation.epochs=1",
        "imitation.minibatch_size=32",
        "imitation.critic_warmup=0",
        "train.max_frames=96",
    ),
}


def _compose(config_name: str, *overrides):
    from hydra import compose, initialize_config_dir

    import uav_snn_rl.cli.evaluate  # noqa: F401  (registers the eval schema)
    import uav_snn_rl.training.config  # noqa: F401  (registers the training schema)
    from uav_snn_rl.conf import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The three kinds of checkpoint, each trained once (tiny) by the training command's own ``run``: a sweep
    directory of runs named by their kind."""
    from uav_snn_rl.cli.train import run

    sweep = tmp_path_factory.mktemp("sweep")
    out = {}
    for kind, overrides in KINDS.items():
        run_dir = sweep / kind
        run(_compose("config", *_short_run_defaults(overrides)), str(run_dir))
        out[kind] = run_dir
    return out


def _final(runs, kind) -> str:
    return str(runs[kind] / "checkpoints" / "final.pt")


def _eval(tmp_path, *overrides) -> dict:
    """``uav-snn-eval`` in process (its config, its run_eval)."""
    from uav_snn_rl.cli.evaluate import run_eval

    return run_eval(_compose("eval", "progress=false", *overrides), str(tmp_path))


# ------------------------------------------------------------------------------------------------ the object


def _rollout(env, steps: int = 6):
    torch.manual_seed(3)  # the random actions of the rollout
    return env.rollout(steps, break_when_any_done=False)


@pytest.mark.parametrize(
    "given",
    [
        {},
        {"task": "offsets", "ranges": "heldout"},
        {"task": "full", "body": "quadrotor"},
        {"body": "x500", "window_size": 30.0},
        {"task": "offsets", "replay_failed": 0.5, "edge_power": 0.5, "privileged": True},
    ],
)
def test_the_spec_builds_the_env_make_env_builds_bit_for_bit(given):
    spec = EnvSpec(**given)
    loose = dict(given)
    window = loose.pop("window_size", 20.0)
    if loose.pop("privileged", False):
        loose["privileged"] = True
    want = _rollout(make_env(num_envs=4, window_size=window, seed=5, params=TaskParams(), **loose))
    got = _rollout(spec.make_env(4, seed=5))
    keys = sorted(want.keys(True, True), key=str)
    assert sorted(got.keys(True, True), key=str) == keys
    for key in keys:
        assert torch.equal(got[key], want[key]), key
    assert spec.observation_width == got["observation"].shape[-1]


def test_the_spec_is_frozen_and_holds_a_validated_level():
    spec = EnvSpec(task="offsets")
    assert spec.task.name == "offsets" and EnvSpec(task=spec.task).task is spec.task  # validated once
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.body = "quadrotor"
    assert EnvSpec().is_paper and EnvSpec().body == "point_mass" and EnvSpec().window_size == 20.0
    assert EnvSpec(body="quadrotor").has_teacher and not EnvSpec().has_teacher


@pytest.mark.parametrize(
    ("given", "message"),
    [
        ({"body": "blimp"}, "body='blimp' is invalid: must be one of point_mass, quadrotor, x500"),
        ({"ranges": "test"}, "ranges='test' is invalid: must be one of train, heldout"),
        ({"window_size": 150.0}, r"env.window_size=150.0 is invalid: must be in \(0, 100.0\] \(the box\)"),
        (
            {"task": {"name": "t", "observation": "relative"}, "body": "quadrotor"},
            "task.observation='relative' is invalid: must be absolute with body=quadrotor",
        ),
        (
            {
                "task": {
                    "name": "fixed",
                    "num_planes": 1,
                    "track": [{"x": 60, "openings": [{"y": 50, "z": 50, "w": 20, "h": 20}]}],
                },
                "window_size": 30.0,
            },  # noqa: E501
            "env.window_size=30.0 is invalid: must be 20 with task.track",
        ),
        ({"privileged": True}, "model.critic_input='privileged' is invalid: must be observation with task=paper"),
        ({"replay_failed": 0.5}, r"curriculum.replay_failed=0.5 is invalid: must be 0 with task=paper"),
        ({"task": "offsets", "edge_power": 0.0}, r"curriculum.edge_power=0.0 is invalid: must be in \(0, 1\]"),
        ({"task": "offsets", "params": TaskParams(box=120.0)}, "env.box=120.0 is invalid: must be 100.0 with task="),
    ],
)
def test_a_spec_whose_fields_do_not_go_together_is_refused_in_one_line(given, message):
    with pytest.raises(ValueError, match="^" + message) as info:
        EnvSpec(**given)
    assert "\n" not in str(info.value)


def test_one_helper_words_every_refusal(compose):
    from uav_snn_rl.training.config import ConfigError, validate

    with pytest.raises(ValueError, match=r"^k=1 is invalid: must be r$"):
        refuse("k", 1, "r")
    with pytest.raises(ConfigError, match=r"^task.observation='relative' is invalid: must be absolute with body="):
        validate(compose("experiment=quadrotor", "task=offsets", "task.observation=relative"))


def test_the_config_gives_the_spec_the_trainer_flies(compose):
    from uav_snn_rl.training.config import validate
    from uav_snn_rl.training.trainer import build

    cfg = compose("experiment=fast", "task=offsets", "collector.num_envs=4", "model.critic_input=privileged")
    spec = validate(cfg)
    assert spec == EnvSpec.from_config(cfg) and spec.privileged and spec.task.name == "offsets"
    parts = build(cfg, spec)
    assert parts.spec is spec and parts.env.base_env.privileged
    assert spec.evaluation("heldout") == dataclasses.replace(spec, privileged=False, ranges="heldout")


# ------------------------------------------------------------------------------- every command, every kind


@pytest.mark.parametrize("kind", KINDS)
def test_train_writes_a_checkpoint_of_its_own_level_and_body(runs, kind):
    spec = EnvSpec.from_checkpoint(_final(runs, kind))
    assert spec.task.name == ("offsets" if kind == "offsets" else "paper")
    assert spec.body == ("quadrotor" if kind == "quadrotor" else "point_mass")
    ev = json.loads((runs[kind] / "eval.json").read_text())
    assert ev["task"] == spec.task.name and ev.get("body", "point_mass") == spec.body and ev["episodes"] == 8


@pytest.mark.parametrize("kind", KINDS)
def test_eval_flies_the_checkpoints_own_env(runs, kind, tmp_path):
    out = _eval(tmp_path, f"checkpoint={_final(runs, kind)}", "episodes=4", "baselines=false", "quantize=int8")
    spec = EnvSpec.from_checkpoint(_final(runs, kind))
    assert out["task"] == spec.task.name and out.get("body", "point_mass") == spec.body
    assert out["ranges"] == (None if spec.is_paper else "heldout")
    assert [r["policy"] for r in out["quantized"]] == ["pytorch float32", "pytorch int8"]


@pytest.mark.parametrize("kind", KINDS)
def test_the_flight_profile_flies_the_checkpoints_level_and_body(runs, kind, capsys):
    from uav_snn_rl.cli.aggregate import main as aggregate_main
    from uav_snn_rl.evaluation.flight_profile import flight_profile
    from uav_snn_rl.policy import load_actor

    assert aggregate_main(["--flight-profile", _final(runs, kind), "--episodes", "4", "--steps", "4"]) == 0
    assert "success " in capsys.readouterr().out
    actor, spec, _ = load_actor(_final(runs, kind))
    prof = flight_profile(actor, spec, episodes=4)
    assert prof["rows"][0]["flying"] == 4 and all(isinstance(r["a_x"], float) for r in prof["rows"])


@pytest.mark.parametrize("kind", KINDS)
def test_qat_tunes_on_the_checkpoints_level_and_body(runs, kind, tmp_path, capsys):
    from uav_snn_rl.cli.qat import main as qat_main
    from uav_snn_rl.policy import load_actor

    out = tmp_path / "qat.pt"
    assert qat_main([_final(runs, kind), str(out), "--rounds", "1", "--episodes", "4", "--steps", "2"]) == 0
    assert "wrote" in capsys.readouterr().out
    _, spec, data = load_actor(str(out))
    assert spec == EnvSpec.from_checkpoint(_final(runs, kind)) and len(data["qat"]["mse_before_after_each_round"]) == 1


@pytest.mark.parametrize("kind", KINDS)
def test_nir_export_and_eval_policy_nir_fly_the_checkpoints_env(runs, kind, tmp_path):
    from uav_snn_rl.cli.export_nir import main as export_main

    graph = tmp_path / "p.nir"
    export_main([f"checkpoint={_final(runs, kind)}", f"out={graph}", "form=norse"])
    out = _eval(
        tmp_path / "ev",
        "policy=nir",
        f"nir={graph}",
        "nir_runtime=norse",
        f"checkpoint={_final(runs, kind)}",
        "episodes=4",
    )
    spec = EnvSpec.from_checkpoint(_final(runs, kind))
    assert out["task"] == spec.task.name and out["body"] == spec.body
    rows = {r["policy"]: r for r in out["rows"]}
    assert rows["norse float32"]["events"] == rows["pytorch float32"]["events"]


def test_eval_policy_nir_flies_a_level_given_on_evaluation_or_refuses_it(runs, tmp_path):
    from uav_snn_rl.cli.export_nir import main as export_main

    graph = tmp_path / "p.nir"
    export_main([f"checkpoint={_final(runs, 'offsets')}", f"out={graph}", "form=norse"])
    nir = ("policy=nir", f"nir={graph}", "nir_runtime=norse", "episodes=2")
    assert _eval(tmp_path / "a", *nir, "task=full")["task"] == "full"
    with pytest.raises(ValueError, match=r"^task='paper' is invalid: must be what the policy reads: 21 features"):
        _eval(tmp_path / "b", *nir, "task=paper")


def test_aggregate_evaluates_each_runs_final_policy_on_its_training_ranges(runs, capsys):
    from uav_snn_rl.cli.aggregate import main as aggregate_main

    sweep = runs["paper"].parent
    assert aggregate_main(["--task-table", str(sweep), "--train-ranges", "--json"]) == 0
    rows = {r["run"]: r for r in json.loads(capsys.readouterr().out)}
    assert {r["level"] for r in rows.values()} == {"paper", "offsets"}
    assert rows["quadrotor"]["body"] == "quadrotor"
    assert all(r["train_success"] is not None for r in rows.values())
    cached = json.loads((runs["offsets"] / "eval_train.json").read_text())
    assert 0 <= cached["success_rate"] <= 1


@pytest.mark.parametrize("kind", KINDS)
def test_load_policy_maps_what_each_env_returns_to_its_bodys_action(runs, kind):
    from uav_snn_rl import load_policy

    policy = load_policy(_final(runs, kind))  # tests/test_policy.py flies each kind in depth
    assert policy(torch.zeros(policy.observation_width) + 10.0).shape == (policy.action_dim,)


# ------------------------------------------------------------------------------ overrides on evaluation


def test_a_levels_ranges_given_on_evaluation_are_flown(runs, tmp_path):
    ck = f"checkpoint={_final(runs, 'offsets')}"
    tiny = ("task=offsets", "task.heldout.width=[1,1]", "task.heldout.height=[1,1]")
    out = _eval(tmp_path / "a", ck, "episodes=4", "baselines=false", *tiny)
    sizes = {(o["w"], o["h"]) for t in out["trajectories"] for plane in t["layout"] for o in plane["openings"]}
    assert sizes == {(1.0, 1.0)}
    partial = _eval(tmp_path / "b", ck, "episodes=4", "baselines=false", "+task.heldout.width=[2,2]")
    assert {o["w"] for t in partial["trajectories"] for p in t["layout"] for o in p["openings"]} == {2.0}
    assert partial["task"] == "offsets"  # the stored level, with the key given
    other = _eval(tmp_path / "c", ck, "episodes=4", "baselines=false", "task=full")  # as wide: the same features
    assert other["task"] == "full"
    stored = _eval(tmp_path / "d", ck, "episodes=4", "baselines=false")
    assert {o["w"] for t in stored["trajectories"] for p in t["layout"] for o in p["openings"]} != {1.0}


def test_a_body_given_on_evaluation_is_flown_when_the_policy_reads_it(runs, tmp_path):
    out = _eval(tmp_path, f"checkpoint={_final(runs, 'quadrotor')}", "episodes=4", "baselines=false", "body=x500")
    assert out["body"] == "x500"


@pytest.mark.parametrize(
    ("kind", "overrides", "message"),
    [
        ("offsets", ["task=paper"], r"^task='paper' is invalid: must be what the policy reads: 21 features"),
        ("offsets", ["task.observe_next=false"], r"^task.observe_next=False is invalid: must be what the policy"),
        ("paper", ["task=offsets"], r"^task='offsets' is invalid: must be what the policy reads: 6 features"),
        ("paper", ["body=quadrotor"], r"^body='quadrotor' is invalid: must be a body with 3 action dimensions"),
        ("quadrotor", ["body=point_mass"], r"^body='point_mass' is invalid: must be a body with 4 action"),
        ("quadrotor", ["task=offsets", "+task.observation=relative"], r"^task.observation='relative' is invalid"),
        ("offsets", ["task.heldout.width=[0,1]"], r"^task.heldout.width=\[0, 1\] is invalid: must be > 0"),
        ("paper", ["window_size=150"], r"^env.window_size=150.0 is invalid"),
        ("offsets", ["ranges=test"], r"^ranges='test' is invalid: must be one of train, heldout"),
    ],
)
def test_an_override_the_policy_cannot_fly_is_refused_in_one_line_naming_the_key(
    runs, kind, overrides, message, tmp_path
):
    level = ["task=offsets"] if kind == "offsets" and overrides[0].startswith("task.") else []
    with pytest.raises(ValueError, match=message) as info:
        _eval(tmp_path, f"checkpoint={_final(runs, kind)}", "episodes=2", *level, *overrides)
    assert "\n" not in str(info.value)


def test_the_eval_command_refuses_an_override_with_one_line_and_exit_2(runs, tmp_path):
    args = [f"checkpoint={_final(runs, 'offsets')}", "task=paper", f"hydra.run.dir={tmp_path}", "progress=false"]
    out = subprocess.run(
        [sys.executable, "-m", "uav_snn_rl.cli.evaluate", *args], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: task='paper' is invalid: must be what the policy reads: 21 features (trained on task='offsets', "
        "body=point_mass), not 6"
    ]
