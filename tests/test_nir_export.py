"""NIR export of the spiking actor: round trips through snnTorch's importer and nirtorch, and the CLI.

snnTorch 1.0's ``import_from_nir`` builds every NIR ``LIF`` as ``Leaky(reset_mechanism="zero",
reset_delay=False)`` -- NIR's reset-to-``v_reset`` -- while the actor was trained with subtract reset and
``reset_delay=True``. The tests pin that down: the stock import runs exactly the zero-reset dynamics (and so
differs from the actor once neurons spike); with the trained reset restored (``to_snntorch``) it reproduces the
actor's mean and std to 1e-5. The ``exact`` form needs no such fix-up.
"""

import os
import subprocess
import sys

import nir
import numpy as np
import pytest
import snntorch as snn
import torch
from snntorch.import_nir import import_from_nir

from tests.conftest import ROOT
from uav_snn_rl.checkpoint import save_checkpoint
from uav_snn_rl.cli.export_nir import main
from uav_snn_rl.export.nir_export import (
    action_from_membrane,
    export_actor_to_nir,
    run_snntorch,
    to_snntorch,
    warnings_quiet,
)
from uav_snn_rl.models import make_actor, network_body, policy_head

T = 20
ONE_THREAD = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def actor_obs():
    torch.manual_seed(0)
    actor = make_actor(None).eval()
    obs = 3.0 * torch.randn(64, 6)  # scaled so the hidden layers fire (checked below)
    return actor, obs


def reference(actor, obs):
    head = policy_head(actor)
    with torch.no_grad():
        loc, scale, _ = head(obs)
        mem, _, trains = head.body(obs, return_trains=True)
    return loc, scale, mem, [t.mean().item() for t in trains]


def run_stock(net, obs, steps):
    """Drive a snnTorch-imported GraphExecutor by hand: same input each step, state passed back; the Leaky
    modules (init_hidden=True) keep their membranes in ``.mem``."""
    state = None
    with torch.no_grad():
        for _ in range(steps):
            out, state = net(obs, state)
    return out, net.lif_out.mem


def zero_reset_membrane(actor, obs, steps):
    """What NIR's LIF (reset to v_reset=0 at once, as snnTorch imports it) computes, written out independently."""
    body = network_body(actor)
    layers = [*body.hidden, None]
    w = torch.cat([h.weight for h in body.heads]), torch.cat([h.bias for h in body.heads])
    mems = [None] * len(layers)
    with torch.no_grad():
        for _ in range(steps):
            x = obs
            for i, layer in enumerate(layers):
                cur = layer(x) if layer is not None else torch.nn.functional.linear(x, *w)
                v = body.beta * (mems[i] if mems[i] is not None else torch.zeros_like(cur)) + cur
                x = (v > body.threshold).float()
                mems[i] = v * (1 - x)
    return mems[-1]


def test_lif_form_round_trips_through_snntorch_import(actor_obs, tmp_path):
    actor, obs = actor_obs
    loc, scale, mem, rates = reference(actor, obs)
    assert all(0.02 < r < 0.9 for r in rates), rates  # the hidden layers spike: the reset matters
    path = tmp_path / "policy.nir"
    nir.write(path, export_actor_to_nir(actor))
    graph = nir.read(path)

    # structure, parameters and read-out metadata survive the file
    assert [type(graph.nodes[k]).__name__ for k in ("fc1", "lif1", "fc2", "lif2", "fc_out", "lif_out")] == [
        "Affine",
        "LIF",
        "Affine",
        "LIF",
        "Affine",
        "LIF",
    ]
    body = network_body(actor)
    np.testing.assert_array_equal(graph.nodes["fc1"].weight, body.hidden[0].weight.detach().numpy())
    np.testing.assert_array_equal(graph.nodes["fc_out"].weight[3:], body.heads[1].weight.detach().numpy())
    np.testing.assert_array_equal(graph.nodes["fc_out"].bias[:3], body.heads[0].bias.detach().numpy())
    lif = graph.nodes["lif_out"]
    np.testing.assert_allclose(1 - 1e-4 / lif.tau, 0.9, rtol=1e-12)
    np.testing.assert_allclose(lif.r * 1e-4 / lif.tau, 1.0, rtol=1e-12)  # NIR input scale exactly 1
    md = graph.metadata
    assert (md["num_steps"], md["action_bound"], md["min_std"], md["max_std"]) == (T, 0.7, 0.03, 1.0)
    assert bool(md["squash_mean"]) and md["reset_mechanism"] == "subtract" and bool(md["reset_delay"])
    assert "0.7*tanh(m[:3])" in md["readout"] and "softplus(m[3:]) + 0.03" in md["readout"]

    # snnTorch's stock import: zero reset, no reset delay -- exactly NIR's LIF, not the trained neuron
    with warnings_quiet():
        stock = import_from_nir(nir.read(path))
    leakies = [m for m in stock.modules() if isinstance(m, snn.Leaky)]
    assert [(m.reset_mechanism, m.reset_delay) for m in leakies] == [("zero", False)] * 3
    _, stock_mem = run_stock(stock, obs, T)
    torch.testing.assert_close(stock_mem, zero_reset_membrane(actor, obs, T), atol=1e-5, rtol=0)
    assert (stock_mem - mem).abs().max() > 0.1  # the mismatch is real

    # with the trained reset restored, the imported network is the actor
    net = to_snntorch(path)
    assert [(m.reset_mechanism, m.reset_delay) for m in net.modules() if isinstance(m, snn.Leaky)] == [
        ("subtract", True)
    ] * 3
    _, m = run_stock(net, obs, T)
    torch.testing.assert_close(m, mem, atol=1e-5, rtol=0)
    mean = md["action_bound"] * torch.tanh(m[:, :3])
    torch.testing.assert_close(mean, policy_head(actor)(obs)[0].detach(), atol=1e-5, rtol=0)
    # the helpers give the same
    mean2, std2 = action_from_membrane(run_snntorch(net, obs, int(md["num_steps"])), md)
    torch.testing.assert_close(mean2, loc, atol=1e-5, rtol=0)
    torch.testing.assert_close(std2, scale, atol=1e-5, rtol=0)


class _LI(torch.nn.Module):
    """NIR LI, Euler step of tau dv/dt = -v + r I at dt: v <- (1 - dt/tau) v + (r dt/tau) I."""

    def __init__(self, node, dt=1e-4):
        super().__init__()
        self.decay = torch.tensor(1 - dt / node.tau, dtype=torch.float32)
        self.scale = torch.tensor(node.r * dt / node.tau, dtype=torch.float32)

    def forward(self, x, state=None):
        v = self.scale * x if state is None else self.decay * state + self.scale * x
        return v, v


class _Threshold(torch.nn.Module):
    def __init__(self, node):
        super().__init__()
        self.thr = torch.tensor(node.threshold, dtype=torch.float32)

    def forward(self, x):
        return (x > self.thr).float()


def _affine(node):
    lin = torch.nn.Linear(node.weight.shape[1], node.weight.shape[0])
    lin.weight.data, lin.bias.data = torch.tensor(node.weight), torch.tensor(node.bias)
    return lin


def test_exact_form_runs_the_trained_dynamics(actor_obs, tmp_path):
    import nirtorch

    actor, obs = actor_obs
    loc, scale, mem, _ = reference(actor, obs)
    path = tmp_path / "exact.nir"
    nir.write(path, export_actor_to_nir(actor, form="exact"))
    graph = nir.read(path)
    assert isinstance(graph.nodes["mem1"], nir.LI) and isinstance(graph.nodes["spk1"], nir.Threshold)
    assert ("reset1", "mem1") in graph.edges and ("mem_out", "output") in graph.edges
    with warnings_quiet():
        net = nirtorch.nir_to_torch(graph, {nir.LI: _LI, nir.Threshold: _Threshold, nir.Affine: _affine})
    state = None
    with torch.no_grad():
        for _ in range(int(graph.metadata["num_steps"])):
            m, state = net(obs, state)  # the reset edge is a cycle: nirtorch feeds it back one step later
    torch.testing.assert_close(m, mem, atol=1e-5, rtol=0)
    mean, std = action_from_membrane(m, graph.metadata)
    torch.testing.assert_close(mean, loc, atol=1e-5, rtol=0)
    torch.testing.assert_close(std, scale, atol=1e-5, rtol=0)


def test_leaky_integrator_readout_round_trips_in_both_forms(tmp_path):
    """model.head_reset=none: the output layer never fires. form=lif writes it as a LIF snnTorch imports (a
    threshold it cannot reach); form=exact as an LI with nothing after it. Both give the actor's mean and std."""
    import nirtorch
    from omegaconf import OmegaConf

    torch.manual_seed(0)
    actor = make_actor(OmegaConf.create({"name": "snn", "head_reset": "none", "squash_mean": False})).eval()
    obs = 3.0 * torch.randn(64, 6)
    loc, scale, mem, _ = reference(actor, obs)
    # the read-out exceeds the threshold, where a firing head would have reset: the two heads really differ
    assert mem.max() > 2.0
    subtract = make_actor(OmegaConf.create({"name": "snn", "squash_mean": False})).eval()
    subtract.load_state_dict(actor.state_dict())
    assert (reference(subtract, obs)[2] - mem).abs().max() > 0.5

    nir.write(tmp_path / "lif.nir", export_actor_to_nir(actor))
    graph = nir.read(tmp_path / "lif.nir")
    assert graph.metadata["head_reset"] == "none" and not bool(graph.metadata["squash_mean"])
    assert np.all(graph.nodes["lif_out"].v_threshold > 1e30) and np.all(graph.nodes["lif1"].v_threshold == 1.0)
    mean, std = action_from_membrane(run_snntorch(to_snntorch(graph), obs, T), graph.metadata)
    torch.testing.assert_close(mean, loc, atol=1e-5, rtol=0)
    torch.testing.assert_close(std, scale, atol=1e-5, rtol=0)

    nir.write(tmp_path / "exact.nir", export_actor_to_nir(actor, form="exact"))
    graph = nir.read(tmp_path / "exact.nir")
    assert "spk_out" not in graph.nodes and "reset_out" not in graph.nodes
    assert ("mem_out", "output") in graph.edges and ("reset2", "mem2") in graph.edges
    with warnings_quiet():
        net = nirtorch.nir_to_torch(graph, {nir.LI: _LI, nir.Threshold: _Threshold, nir.Affine: _affine})
    state = None
    with torch.no_grad():
        for _ in range(T):
            m, state = net(obs, state)
    torch.testing.assert_close(m, mem, atol=1e-5, rtol=0)


def test_ann_actor_is_refused(tmp_path, capsys):
    from omegaconf import OmegaConf

    with pytest.raises(ValueError, match="only spiking actors"):
        export_actor_to_nir(make_actor(OmegaConf.create({"name": "ann"})))
    ckpt = tmp_path / "ann.pt"
    save_checkpoint(ckpt, {"model_config": {"name": "ann"}, "env_config": {}, "actor": {}})
    with pytest.raises(SystemExit) as exc:
        main([f"checkpoint={ckpt}", f"out={tmp_path / 'x.nir'}"])
    assert exc.value.code == 2
    assert (
        capsys.readouterr().err.strip()
        == f"error: only spiking actors can be exported: checkpoint {str(ckpt)!r} has model 'ann'"
    )
    for bad in (["out=x.nir"], [f"checkpoint={ckpt}", "bogus=1"], [f"checkpoint={ckpt}", "form=spiky"]):
        with pytest.raises(SystemExit) as exc:
            main(bad)
        assert exc.value.code == 2 and capsys.readouterr().err.startswith("error: ")
    assert not (tmp_path / "x.nir").exists()


def test_cli_missing_checkpoint_is_one_line_error(tmp_path, capsys):
    # in-process (a subprocess only re-pays the torch import): main() must exit 2 with one line, no traceback
    with pytest.raises(SystemExit) as exc:
        main([f"checkpoint={tmp_path / 'nope.pt'}", f"out={tmp_path / 'p.nir'}"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"error: checkpoint {str(tmp_path / 'nope.pt')!r} does not exist"]
    assert not (tmp_path / "p.nir").exists()


def test_cli_missing_optional_dependency_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "nirtorch", None)  # import nirtorch now raises ImportError
    with pytest.raises(SystemExit) as exc:
        main([f"checkpoint={tmp_path / 'a.pt'}"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        'error: the NIR export needs nirtorch, not installed: pip install "uav-snn-rl[nir]"'
    ]


def test_cli_exports_a_training_checkpoint(tmp_path, capsys):
    from uav_snn_rl.policy import load_actor

    run_dir = tmp_path / "run"
    train = subprocess.run(
        [
            sys.executable,
            "-m",
            "uav_snn_rl.cli.train",
            "train.episodes=1",
            "logger=none",
            "train.progress=false",
            "train.report=false",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=ONE_THREAD,
    )
    assert train.returncode == 0, train.stderr[-2000:]
    ckpt = run_dir / "checkpoints" / "last.pt"
    out = tmp_path / "export" / "policy.nir"
    main([f"checkpoint={ckpt}", f"out={out}"])
    assert capsys.readouterr().out.strip().splitlines() == [f"wrote {out}"]

    actor, spec, _ = load_actor(str(ckpt))
    params = spec.params
    obs = 3.0 * torch.randn(32, 6, generator=torch.Generator().manual_seed(1))
    graph = nir.read(out)
    assert graph.metadata["action_bound"] == pytest.approx(params.action_bound)
    net = to_snntorch(graph)
    mean, std = action_from_membrane(run_snntorch(net, obs, int(graph.metadata["num_steps"])), graph.metadata)
    with torch.no_grad():
        loc, scale, _ = policy_head(actor)(obs)
    torch.testing.assert_close(mean, loc, atol=1e-5, rtol=0)
    torch.testing.assert_close(std, scale, atol=1e-5, rtol=0)
