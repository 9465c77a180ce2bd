"""The env as a composition (issue 37): a track, a body and disturbances, each asked through its interface.

`UAVWindowEnv` tests the kind of neither its track nor its body; every body and track has the whole interface;
a new body is its class and its registry entries (shown here with a toy body flown through the env)."""

import ast
import inspect
import textwrap

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from uav_snn_rl.envs import bodies as B
from uav_snn_rl.envs import dynamics, make_env, torchrl_env
from uav_snn_rl.envs.tracks import LevelTrack, PaperTrack, track_for

BODY_INTERFACE = (
    "name action_dim state_width extra_features can_crash action_bound control_dt speed_limit check_level start "
    "integrate feature_scale noise_std features"
).split()
TRACK_INTERFACE = (
    "level ranges layout fixed has_features feature_width feature_scale specs geometry configure prepare start_rows "
    "start after_step set_ranges set_layout check_window_size state load edge_power replay"
).split()
GEOMETRY_INTERFACE = "walls openings_differ plane num_planes stage_reward opening inside_plane observation".split()


def _class_source(cls) -> str:
    return textwrap.dedent(inspect.getsource(cls))


def test_the_env_tests_no_kind_of_track_or_body():
    tree = ast.parse(_class_source(torchrl_env.UAVWindowEnv))
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    attrs = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    for kind in ("PointMass", "POINT_MASS", "Quadrotor", "QUADROTOR", "X500", "PaperTrack", "LevelTrack", "isinstance"):
        assert kind not in names | attrs, f"UAVWindowEnv names {kind}"
    # no comparison of the level (self.task) or the body with anything: their parts answer
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for side in (node.left, *node.comparators):
                text = ast.unparse(side)
                assert text not in ("self.task", "self.body", "self.track"), f"UAVWindowEnv compares {text}"
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert not strings & {"point_mass", "quadrotor", "x500", "paper"}


def test_the_checker_sees_an_identity_test():
    class Probe:
        def step(self):
            return self.body is dynamics.POINT_MASS

    tree = ast.parse(_class_source(Probe))
    assert "POINT_MASS" in {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}


@pytest.mark.parametrize("name", sorted(B.BODIES))
def test_every_body_has_the_whole_interface_and_a_reference(name):
    body = B.BODIES[name]
    missing = [m for m in BODY_INTERFACE if not hasattr(body, m)]
    assert not missing, f"{name} lacks {missing}"
    assert type(body) in B.REFERENCES
    env = make_env(num_envs=2, seed=0, body=name).base_env
    moved = body.integrate(dynamics._TorchOps, env.params, env._state, torch.zeros(2, body.action_dim))
    assert isinstance(moved, dynamics.Moved) and moved.body.shape == (2, body.state_width)
    assert (moved.crashed is not None) == body.can_crash


@pytest.mark.parametrize("task", [None, "offsets"])
def test_every_track_and_its_geometry_have_the_whole_interface(task):
    track = track_for(task, dynamics.TaskParams(), 2, torch.device("cpu"))
    assert isinstance(track, PaperTrack if task is None else LevelTrack)
    track.prepare(torch.full((2, 2), 20.0), torch.Generator().manual_seed(0))
    missing = [m for m in TRACK_INTERFACE if not hasattr(track, m)]
    assert not missing, f"{type(track).__name__} lacks {missing}"
    geo = track.geometry()
    assert not [m for m in GEOMETRY_INTERFACE if not hasattr(geo, m)]


def test_the_paper_track_refuses_the_options_of_a_drawn_layout_in_one_line():
    for kwargs, key in (({"replay_failed": 0.5}, "replay_failed"), ({"edge_power": 0.5}, "edge_power")):
        with pytest.raises(ValueError, match=f"^{key}=0.5 is invalid: must be"):
            make_env(num_envs=1, **kwargs)
    with pytest.raises(ValueError, match="^privileged=True is invalid"):
        make_env(num_envs=1, privileged=True)
    with pytest.raises(ValueError, match="a layout needs a level"):
        make_env(num_envs=1).base_env.set_layout([{"x": 60.0, "openings": []}])


class SlowPointMass(dynamics.PointMass):
    """A toy body for the test: the point mass at half its thrust, observing its own speed (one feature)."""

    name = "slow_point_mass"
    extra_features = 1

    def action_bound(self, params):
        return 0.5 * params.action_bound

    def features(self, state, target, noise=None):
        return torch.cat([target, state.vel.norm(dim=-1, keepdim=True)], -1)

    def feature_scale(self, target_scale):
        return torch.cat([target_scale, torch.tensor([3.0])])

    def __eq__(self, other):
        return type(other) is SlowPointMass

    def __hash__(self):
        return hash(SlowPointMass)


def test_a_new_body_is_its_class_and_its_registry_entries(monkeypatch):
    slow = SlowPointMass()
    monkeypatch.setitem(B.BODIES, slow.name, slow)
    monkeypatch.setitem(B.REFERENCES, SlowPointMass, B.REFERENCES[dynamics.PointMass])
    for task in (None, "offsets"):
        env = make_env(num_envs=3, seed=0, task=task, body=slow.name)
        check_env_specs(env)
        base = env.base_env
        assert base.action_spec.high.max().item() == pytest.approx(0.35)
        assert base.observation_spec["features"].shape[-1] == base.track.feature_width + 1
        td = env.rollout(5)
        assert td["next", "features"].shape == (3, 5, base.track.feature_width + 1)
        assert B.reference_controller(base)(td[:, -1]["state"]).shape == (3, 3)
