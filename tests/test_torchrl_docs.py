"""docs/torchrl.md's recipes run as they stand: each python block as a script of its own, in a fresh process."""

import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT

BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "torchrl.md").read_text(), flags=re.S)


def test_the_page_has_its_recipes():
    assert len(BLOCKS) == 6


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_recipe_runs(index, tmp_path):
    script = tmp_path / f"recipe_{index}.py"
    script.write_text(BLOCKS[index])
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def _recipe_actor(body_keyword: str = 'body="quadrotor", '):
    """The first recipe's env and actor (its lines before the critic), run in this process; ``body_keyword``
    replaced by nothing flies the point mass."""
    block = BLOCKS[0]
    assert body_keyword in block
    prefix = block[: block.index("critic = ")]
    if body_keyword != 'body="quadrotor", ':
        prefix = prefix.replace('body="quadrotor", ', body_keyword)
    namespace: dict = {}
    exec(compile(prefix, "docs/torchrl.md", "exec"), namespace)
    return namespace["env"], namespace["actor"], namespace["mlp"]


@pytest.mark.parametrize("body", ['body="quadrotor", ', ""], ids=["quadrotor", "point_mass"])
def test_the_recipes_actor_reaches_the_whole_command_range(body):
    """Issue 40, point 5: the recipe's TanhNormal spans the env's raw action spec, so the command the env
    receives reaches the body's bound on every axis, both ways (without low/high it stops at tanh(1) = 0.76)."""
    import torch
    from tensordict.nn import InteractionType, set_interaction_type

    from uav_snn_rl.envs import TanhActionScaling

    env, actor, mlp = _recipe_actor(body)
    scaling = next(t for t in env.transform if isinstance(t, TanhActionScaling))
    bound = scaling.bound
    assert bound == (1.0 if body else 0.7)
    dim = env.action_spec.shape[-1]
    last = [m for m in mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
    td = env.reset()
    for sign in (1.0, -1.0):
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()
            last.bias[:dim] = sign * 20.0  # the mean far out on every axis
        for mode in (InteractionType.DETERMINISTIC, InteractionType.RANDOM):
            with torch.no_grad(), set_interaction_type(mode):
                out = actor(td.clone())
            command = env.transform.inv(out.clone())["action"]  # what the env's body receives
            assert command.shape == (env.batch_size[0], dim)
            assert bool((sign * command >= 0.999 * bound).all()), (mode, command)
            assert bool((command.abs() <= bound).all())
