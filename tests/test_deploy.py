"""The exported policy in other (NIR) runtimes (Norse 1.1, Rockpool 3.1) and under int8 quantisation.

Each runtime reads the form written for its importer and runs its own neuron modules; the tests check, against
our actor, the spikes of every hidden neuron at every step, the read-out membrane, and closed-loop flights through
our env (success, flight length, spikes, actions on the same observations). Spike-for-spike equality holds up to
float32 rounding: the runtimes compute ``beta*(v - thr) + I - (1-beta)*thr`` (Rockpool: ``beta*(v + x/beta)``)
where we compute ``beta*v + I - thr``, equal in exact arithmetic; a membrane within a few ulp of the threshold can
then fire in one and not the other (docs/deploy.md). Which membranes land there depends on the host (its float
order: MKL's exp and matmul kernels differ between AVX2 and AVX-512), and what follows does not: a flipped spike
changes the membranes after it by the threshold, and with firing heads one head spike moves an action by 1e-2. So
the flights are checked for that claim itself: decisions whose spikes all agree agree to float rounding, few
decisions have a differing spike, and each primary one (its inputs agree) is at a rounding-borderline membrane.
"""

import subprocess
import sys

import nir
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from tests.conftest import ROOT
from uav_snn_rl.checkpoint import save_checkpoint
from uav_snn_rl.cli.export_nir import main as export_main
from uav_snn_rl.envs.config import EnvConfig
from uav_snn_rl.export.deploy import evaluate_nir
from uav_snn_rl.export.nir_export import MissingDependencyError, write_nir
from uav_snn_rl.export.nir_runtimes import NirFileError, load_nir_runtime
from uav_snn_rl.export.quantize import FixedPoint, FixedPointBody, int_weights, quantize_graph, quantize_weight
from uav_snn_rl.models import make_actor, policy_head

NIR_RUNTIMES = ("norse", "rockpool")
HEADS = ("none", "subtract")  # the fast preset's leaky-integrator heads; the paper's firing heads
# env-action units (bound 0.7): the largest difference on the same observations where every spike agrees (float32
# rounding); a decision with a flipped spike is not held to it (one head spike moved an action by 0.024)
ACTION_TOLERANCE = 1e-3
# float32 ulp: how far from the threshold our membrane may be where a spike whose inputs agree differs. Near the
# threshold the runtimes' membranes differ from ours by up to ~30 ulp (Rockpool, 20 steps); the flip seen on an
# AVX-512 host was 2 ulp from it; a wrong neuron would flip spikes at any distance
BORDERLINE_ULP = 64


@pytest.fixture(autouse=True)
def one_thread():
    """Small batches: one thread is several times faster than two on a shared machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _actor(head_reset: str, seed: int = 0):
    torch.manual_seed(seed)
    cfg = {"head_reset": head_reset, "init_std": 0.25, "squash_mean": head_reset == "subtract"}
    return make_actor(OmegaConf.create(cfg)).eval(), cfg


def _checkpoint(tmp_path, head_reset: str):
    actor, cfg = _actor(head_reset)
    path = tmp_path / f"{head_reset}.pt"
    env = OmegaConf.to_container(OmegaConf.structured(EnvConfig))
    env["max_steps"] = 30  # an untrained actor flies to the time limit: a short one keeps the test fast
    save_checkpoint(path, {"model_config": cfg, "actor": actor.state_dict(), "env_config": env})
    return path


def _reference(actor, obs):
    body = policy_head(actor).body
    body.kernel = "torch"  # the pure-torch loop: nn.Linear on the spikes, as both runtimes compute the currents
    with torch.no_grad():
        return body(obs, return_trains=True)


@pytest.mark.parametrize("nir_runtime", NIR_RUNTIMES)
@pytest.mark.parametrize("head_reset", HEADS)
def test_nir_runtime_runs_our_neuron_spike_for_spike(nir_runtime, head_reset, tmp_path):
    actor, _ = _actor(head_reset)
    obs = 2.0 * torch.randn(256, 6, generator=torch.Generator().manual_seed(1))
    m_ref, _, trains_ref = _reference(actor, obs)
    path = write_nir(actor, tmp_path / "p.nir", nir_runtime)
    net = load_nir_runtime(path, nir_runtime)
    m, trains = net(obs)
    for ours, theirs in zip(trains_ref, trains):
        ours = ours.movedim(0, 1)
        assert ours.shape == theirs.shape and ours.sum() > 1000  # [B, T, N], and the layer fires
        assert int((ours != theirs).sum()) <= 4  # of 256 x 20 x N spikes: only rounding-borderline ones
    close = (m - m_ref).abs().max(-1).values < 1e-4
    assert close.float().mean() > 0.98  # the read-out of (almost) every row agrees to float rounding


@pytest.mark.parametrize("nir_runtime", NIR_RUNTIMES)
@pytest.mark.parametrize("head_reset", HEADS)
def test_nir_runtime_flies_the_episodes_as_the_pytorch_policy(nir_runtime, head_reset, tmp_path):
    ckpt = _checkpoint(tmp_path, head_reset)
    export_main([f"checkpoint={ckpt}", f"out={tmp_path / 'p.nir'}", f"form={nir_runtime}"])
    quantize = "int8" if head_reset == "none" else "none"  # int8 once per runtime (its rows cost a flight each)
    out = evaluate_nir(tmp_path / "ev", str(tmp_path / "p.nir"), nir_runtime, str(ckpt), quantize, episodes=6)
    rows = {r["policy"]: r for r in out["rows"]}
    rt, ours = rows[f"{nir_runtime} float32"], rows["pytorch float32"]
    # the untrained actor flies every episode to the 30-step limit in both rows: no flipped spike changes that
    assert rt["success_rate"] == ours["success_rate"] and rt["mean_steps"] == ours["mean_steps"]
    assert rt["max_action_diff_no_flip"] <= ACTION_TOLERANCE  # every spike agrees: float32 rounding only
    assert rt["mean_action_diff"] <= rt["max_action_diff"] and rt["max_action_diff_no_flip"] <= rt["max_action_diff"]
    # of ~6 x 30 decisions (x 20 steps x 320 neurons): few with a differing spike, each primary one borderline
    assert rt["spike_flip_decisions"] <= 4 and rt["primary_spike_flips"] <= 4
    assert rt["spike_flip_margin_ulp"] <= BORDERLINE_ULP
    assert (rt["spike_flip_decisions"] == 0) == (sum(rt["spike_flips"]) + (rt["head_spike_flips"] or 0) == 0)
    assert (rt["head_spike_flips"] is None) == (head_reset == "none")  # a firing head's spikes are compared too
    if rt["spike_flip_decisions"] == 0:
        assert rt["max_action_diff"] <= ACTION_TOLERANCE
    for layer in ("layer1", "layer2"):
        theirs, mine = rt["spikes"][layer]["spikes_per_decision"], ours["spikes"][layer]["spikes_per_decision"]
        assert theirs == pytest.approx(mine, rel=1e-3)  # a rounding-borderline spike may flip (module docstring)
        assert rt["spikes"][layer]["spikes_per_decision"] > 1.0
    # synaptic operations counted inside the runtime (its spikes x its non-zero weights) = our energy's input
    assert rt["runtime_synops_per_decision"] == pytest.approx(ours["energy"]["snn_synops"], rel=1e-3)
    assert rt["runtime_decisions"] == ours["spikes"]["decisions"]
    if quantize == "int8":
        q = rows[f"{nir_runtime} int8"]
        assert q["runtime_synops_per_decision"] <= q["energy"]["snn_synops"]  # int8 rounds some weights to 0
        assert 0 < q["max_action_diff"] <= 1.4 and rows["pytorch int8"]["spikes"]["decisions"] > 0
    meta = nir.read(tmp_path / "p.nir").metadata
    for key in ("num_steps", "dt", "reset_mechanism", "readout", "action_bound", "env_action", "runtime"):
        assert key in meta


def test_int8_is_symmetric_per_layer_and_fixed_point_rounds_and_saturates():
    w = np.array([[0.5, -1.27], [0.004, 0.0]], dtype=np.float32)
    q, scale = int_weights(w)
    assert q.dtype == np.int8 and int(np.abs(q).max()) == 127 and scale == pytest.approx(1.27 / 127)
    assert np.abs(quantize_weight(w) - w).max() <= scale / 2 + 1e-9
    assert quantize_weight(torch.from_numpy(w)).dtype == torch.float32
    fmt = FixedPoint(16, 10)
    x = torch.tensor([0.0004, 0.0006, 1.0, 40.0, -40.0])  # 0.41 and 0.61 steps of 2^-10
    assert fmt.q(x).tolist() == [0.0, 2**-10, 1.0, 32 - 2**-10, -32.0]
    graph = quantize_graph(nir.NIRGraph(nodes={"a": nir.Affine(weight=w, bias=np.zeros(2))}, edges=[]))
    assert len(np.unique(graph.nodes["a"].weight)) <= 4 and np.array_equal(graph.nodes["a"].weight, quantize_weight(w))


@pytest.mark.parametrize("head_reset", HEADS)
def test_fixed_point_body_without_quantisation_is_our_actor(head_reset):
    actor, _ = _actor(head_reset)
    obs = 2.0 * torch.randn(128, 6, generator=torch.Generator().manual_seed(2))
    m_ref, counts_ref, trains_ref = _reference(actor, obs)
    m, counts, trains = FixedPointBody(policy_head(actor).body, int8=False, fmt=None)(obs)
    assert torch.equal(m, m_ref) and torch.equal(counts, counts_ref)
    assert all(torch.equal(a, b) for a, b in zip(trains, trains_ref))
    m8, _, _ = FixedPointBody(policy_head(actor).body)(obs)  # int8 + Q5.10 states: close, not equal
    assert 0 < float((m8 - m_ref).abs().mean()) < 0.15 * float(m_ref.abs().mean())


# ---------------------------------------------------------------------------------------------- bad input


def test_bad_nir_files_and_nir_runtime_names_are_one_line(tmp_path, monkeypatch):
    actor, _ = _actor("none")
    good = write_nir(actor, tmp_path / "good.nir", "norse")
    (tmp_path / "junk.nir").write_bytes(b"not a nir file at all")
    (tmp_path / "cut.nir").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    for name, match in (("junk.nir", "not a readable NIR file"), ("cut.nir", "not a readable NIR file")):
        with pytest.raises(NirFileError, match=match) as exc:
            load_nir_runtime(tmp_path / name, "norse")
        assert "\n" not in str(exc.value)
    with pytest.raises(NirFileError, match="no such file"):
        load_nir_runtime(tmp_path / "nope.nir", "norse")
    with pytest.raises(NirFileError, match="reads graphs of form=rockpool, this one is form='norse'"):
        load_nir_runtime(good, "rockpool")
    with pytest.raises(ValueError, match="nir_runtime='loihi' is invalid: must be one of norse, rockpool"):
        load_nir_runtime(good, "loihi")
    monkeypatch.setitem(sys.modules, "rockpool", None)  # import rockpool now raises ImportError
    with pytest.raises(MissingDependencyError) as exc:
        load_nir_runtime(good, "rockpool")
    assert str(exc.value) == 'nir_runtime=rockpool needs rockpool, not installed: pip install "uav-snn-rl[deploy]"'
    monkeypatch.setitem(sys.modules, "norse", None)
    with pytest.raises(MissingDependencyError, match=r'needs norse, not installed: pip install --no-deps "norse'):
        load_nir_runtime(good, "norse")


def test_a_graph_of_another_shape_or_without_its_task_is_refused(tmp_path):
    torch.manual_seed(0)
    wide = make_actor(OmegaConf.create({"head_reset": "none"}), in_features=7)
    env = OmegaConf.to_container(OmegaConf.structured(EnvConfig))
    import json

    task = json.dumps({"name": "paper"})
    path = write_nir(wide, tmp_path / "wide.nir", "norse", {"env_config": json.dumps(env), "task_config": task})
    with pytest.raises(NirFileError, match="maps 7 inputs to 6 outputs, but its task observes 6 features"):
        evaluate_nir(tmp_path / "ev", str(path), "norse", episodes=2)
    bare = write_nir(wide, tmp_path / "bare.nir", "norse")
    with pytest.raises(NirFileError, match="does not say which task it flies"):
        evaluate_nir(tmp_path / "ev", str(bare), "norse", episodes=2)


def test_uav_snn_eval_nir_runtime_errors_exit_2_with_one_line(tmp_path):
    actor, _ = _actor("none")
    good = write_nir(actor, tmp_path / "good.nir", "norse")
    cmd = [sys.executable, "-m", "uav_snn_rl.cli.evaluate", "policy=nir", f"nir={good}", f"hydra.run.dir={tmp_path}/e"]
    done = subprocess.run([*cmd, "nir_runtime=spinnaker"], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "error: nir_runtime='spinnaker' is invalid: must be one of norse, rockpool"
    ]
    # the option's old spelling (a bare "runtime" is training's speed-switch group): refused, naming the new one
    done = subprocess.run([*cmd, "runtime=rockpool"], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == ["error: runtime=rockpool is now nir_runtime=rockpool"]


def test_the_deploy_extra_is_installed_by_make_and_leaves_torch_alone():
    from importlib.metadata import version

    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'deploy = ["uav-snn-rl[nir]", "rockpool==3.1.0", "scipy>=1.10"]' in pyproject
    makefile = (ROOT / "Makefile").read_text()
    assert '".[dev,deploy]"' in makefile and '--no-deps "norse==1.1.0"' in makefile
    assert (version("rockpool"), version("norse")) == ("3.1.0", "1.1.0")
    assert version("torch").startswith("2.13.0")


def test_int8_straight_through_rounds_forward_and_passes_the_gradient():
    from uav_snn_rl.export.qat import Int8STE, int8_student

    w = torch.randn(8, 5, generator=torch.Generator().manual_seed(3), requires_grad=True)
    q = Int8STE()(w)
    torch.testing.assert_close(q.detach(), quantize_weight(w.detach()), atol=1e-6, rtol=0)  # w + (q - w): to 1 ulp
    (q * torch.arange(40.0).reshape(8, 5)).sum().backward()
    assert torch.equal(w.grad, torch.arange(40.0).reshape(8, 5))  # straight through: d q / d w = 1
    actor, _ = _actor("none")
    student = int8_student(actor)
    obs = torch.randn(16, 6, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        m_student = policy_head(student).body(obs)[0]
    m_int8 = FixedPointBody(policy_head(actor).body, int8=True, fmt=None)(obs)[0]
    torch.testing.assert_close(m_student, m_int8, atol=1e-5, rtol=0)  # the student runs the int8 network


def test_quantize_and_nir_runtime_options_need_a_policy_that_uses_them():
    from uav_snn_rl.cli.evaluate import EvalConfig, run_eval

    for kw, match in (
        (dict(policy="pd", quantize="int8"), "quantize=int8 needs a spiking policy"),
        (dict(policy="pd", nir_runtime="norse"), "nir= and nir_runtime= are for policy=nir"),
        (dict(policy="nir", nir="p.nir"), "policy=nir needs nir=PATH and nir_runtime=NAME"),
        (dict(policy="learned", quantize="int4"), "quantize='int4' is invalid: must be one of none, int8"),
    ):
        with pytest.raises(ValueError, match=match):
            run_eval(OmegaConf.structured(EvalConfig(progress=False, **kw)), "/nonexistent/never-written")


@pytest.mark.parametrize("nir_runtime", NIR_RUNTIMES)
def test_a_quadrotor_policy_flies_its_body_in_the_runtime_and_another_body_is_refused(nir_runtime, tmp_path):
    """A quadrotor checkpoint (22 inputs: the paper's 6 target features and 16 of its own; 4 CTBR actions) is
    exported with its body in the graph's metadata and flown on the quadrotor, as the PyTorch policy flies it."""
    torch.manual_seed(0)
    cfg = {"head_reset": "none", "init_std": 0.25, "squash_mean": False, "name": "snn"}
    actor = make_actor(OmegaConf.create(cfg), in_features=22, action_dim=4, action_bound=1.0).eval()
    env = OmegaConf.to_container(OmegaConf.structured(EnvConfig))
    env["max_steps"] = 20
    ckpt = tmp_path / "quad.pt"
    save_checkpoint(
        ckpt, {"model_config": cfg, "actor": actor.state_dict(), "env_config": env, "config": {"body": "quadrotor"}}
    )
    export_main([f"checkpoint={ckpt}", f"out={tmp_path / 'q.nir'}", f"form={nir_runtime}"])
    assert load_nir_runtime(tmp_path / "q.nir", nir_runtime).metadata["body"] == "quadrotor"
    out = evaluate_nir(tmp_path / "ev", str(tmp_path / "q.nir"), nir_runtime, str(ckpt), episodes=4)
    rows = {r["policy"]: r for r in out["rows"]}
    rt, ours = rows[f"{nir_runtime} float32"], rows["pytorch float32"]
    assert out["body"] == "quadrotor" and set(rt["events"]) >= {"crashed"}  # the quadrotor's own event is counted
    assert rt["events"] == ours["events"] and rt["mean_steps"] == ours["mean_steps"]
    assert rt["max_action_diff_no_flip"] <= ACTION_TOLERANCE
    with pytest.raises(ValueError, match=r"^body='point_mass' but nir=.* body='quadrotor'"):
        evaluate_nir(tmp_path / "ev2", str(tmp_path / "q.nir"), nir_runtime, episodes=2, body="point_mass")
