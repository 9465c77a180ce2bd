"""``uav-snn-export-nir``: write a trained spiking actor as a NIR graph (Neuromorphic Intermediate Representation).

    uav-snn-export-nir checkpoint=outputs/.../checkpoints/final.pt out=policy.nir
    uav-snn-export-nir checkpoint=PATH out=policy_exact.nir form=exact
    uav-snn-export-nir checkpoint=PATH out=policy_norse.nir form=norse      # or form=rockpool

The actor body is Linear(6->256)+LIF, Linear(256->64)+LIF, and the two output heads (mean, sigma) merged into one
Linear(64->6)+LIF whose rows 0-2 are the mean head and 3-5 the sigma head. Every step gets the same input; after
T steps the output layer's *membrane* ``m`` is the read-out. The neurons are snnTorch ``Leaky`` (subtract reset,
``reset_delay=True``), per step::

    reset_t = H(v_{t-1} - thr)            # from the membrane before the update
    v_t     = beta * v_{t-1} + I_t - thr * reset_t
    s_t     = H(v_t - thr)

With ``model.head_reset=none`` the output layer is a leaky integrator instead (``v_t = beta * v_{t-1} + I_t``,
it never fires): ``form=lif`` writes it as a LIF whose ``v_threshold`` is float32's largest value (snnTorch
imports that), ``form=exact`` as an ``LI`` node with no ``Threshold`` after it, and the metadata's
``head_reset`` says which.

Two forms of graph (``form=``):

``lif`` (default)
    What snnTorch's own exporter (``snntorch.export_nir.export_to_nir``) writes: ``Affine -> LIF -> ... -> LIF``,
    with ``tau = dt/(1-beta)``, ``r = tau/dt``, ``v_leak = 0``, ``v_reset = 0`` at snnTorch's ``dt = 1e-4``
    (so the Euler step of ``tau dv/dt = -v + r I`` is ``v <- beta v + I``). NIR's LIF resets *to* ``v_reset``
    at once, and snnTorch's importer builds ``Leaky(reset_mechanism="zero", reset_delay=False)`` from it: NOT the
    trained dynamics. The graph metadata says so (``reset_mechanism="subtract"``, ``reset_delay=True``) and
    :func:`to_snntorch` imports it and restores the trained reset. A hardware/simulator target must likewise run
    these LIF nodes with subtract reset and delayed reset.
``exact``
    The trained dynamics in NIR's own primitives, no reset convention needed: per layer ``Affine -> LI -> Threshold``
    with the reset as a recurrent edge ``Threshold -> Linear(-thr * I) -> LI`` (the usual discrete-time reading of a
    NIR cycle, as in snnTorch's RLeaky export: the feedback arrives one step later, i.e. ``- thr * s_{t-1}``).
    The output layer's LI feeds the graph output, so the output after step T *is* ``m``. snnTorch's importer
    cannot read LI/Threshold nodes; ``nirtorch.nir_to_torch`` with a node map for them can (see the tests).

``norse`` / ``rockpool``
    The same dynamics written for those runtimes' importers, which read NIR with other conventions (time step,
    reset, synapse): :mod:`uav_snn_rl.export.nir_runtime_forms`; :mod:`uav_snn_rl.export.nir_runtimes` flies them.

All store the read-out in ``graph.metadata`` (``readout``, ``num_steps``, ``action_bound``, ``min_std``, ...);
from a checkpoint also the task (``env_config``, ``task_config``) and the ``body`` it flies.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import json
from pathlib import Path

import numpy as np
import torch

from uav_snn_rl.envs.refusals import refuse
from uav_snn_rl.export.nir_runtime_forms import NEVER_FIRES, NIR_RUNTIME_FORMS

try:
    import nir
except ImportError:  # the CLI says what to install; the functions below need it
    nir = None

FORMS = ("lif", "exact", *NIR_RUNTIME_FORMS)  # the last two: nir_runtime_forms.py (for those runtimes' importers)
DT = 1e-4  # the time step snnTorch's NIR exporter/importer assume: tau = DT / (1 - beta)
USAGE = f"usage: uav-snn-export-nir checkpoint=PATH [out=policy.nir] [form={'|'.join(FORMS)}]"
NIR_PACKAGES = ("nir", "nirtorch")  # the export's optional dependencies
NIR_INSTALL = 'pip install "uav-snn-rl[nir]"'
OBSERVATION_NOTE = (
    "the env's 'observation': paper task [(x_target - x)/box, (y - cy)/box, (z - cz)/box, v/v_max], clipped to "
    "[-5, 5]; a task-family level: its features / scale (uav_snn_rl.envs.FeatureNorm); env_config/task_config "
    "give the task"
)


# ---------------------------------------------------------------------------------------------------- graph


class MissingDependencyError(ImportError):
    """nir or nirtorch is not installed: one line saying what to install."""


def require_nir() -> None:
    """Raise MissingDependencyError unless every one of NIR_PACKAGES can be imported."""
    missing = []
    for name in NIR_PACKAGES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise MissingDependencyError(f"the NIR export needs {' and '.join(missing)}, not installed: {NIR_INSTALL}")


def _check_form(form: str) -> None:
    if form not in FORMS:
        refuse("form", form, f"one of {', '.join(FORMS)}")


def _policy_head(actor):
    """The GaussianPolicyHead of a ProbabilisticActor (or the head itself), whose body must be spiking."""
    from uav_snn_rl.models import policy_head
    from uav_snn_rl.models.spiking import SpikingBody

    try:
        head = policy_head(actor)
    except ValueError:
        raise ValueError(f"expected a policy actor from make_actor, got {type(actor).__name__}") from None
    if not isinstance(head.body, SpikingBody):
        raise ValueError(f"only spiking actors can be exported (this actor's body is {type(head.body).__name__})")
    return head


def _layers(body) -> list[tuple[np.ndarray, np.ndarray]]:
    """(weight, bias) per layer as float32 arrays; the heads merged into one output layer."""
    layers = [(layer.weight, layer.bias) for layer in body.hidden]
    layers.append((torch.cat([h.weight for h in body.heads], 0), torch.cat([h.bias for h in body.heads], 0)))
    return [(w.detach().cpu().float().numpy().copy(), b.detach().cpu().float().numpy().copy()) for w, b in layers]


def readout_metadata(head, form: str) -> dict:
    body, a = head.body, head.action_dim
    mean = f"mean = {head.action_bound:g}*tanh(m[:{a}])" if head.squash_mean else f"mean = m[:{a}]"
    where = _READOUT_WHERE[form]
    return {
        "producer": "uav_snn_rl.export.nir_export",
        "form": form,
        "readout": (
            f"run T={body.num_steps} steps with the same input; {where} is m; {mean}; "
            f"std = clamp(softplus(m[{a}:]) + {head.min_std:g}, {head.min_std:g}, {head.max_std:g})"
        ),
        "num_steps": int(body.num_steps),
        "action_dim": int(a),
        "action_bound": float(head.action_bound),
        "squash_mean": bool(head.squash_mean),
        "min_std": float(head.min_std),
        "max_std": float(head.max_std),
        "beta": float(body.beta),
        "threshold": float(body.threshold),
        "dt": 1.0 if form == "rockpool" else DT,  # rockpool: the dt its importer derives (tau_mem/(1+r))
        "reset_mechanism": "subtract",
        "reset_delay": True,
        # "none": the output layer is a leaky integrator (it never fires; written with v_threshold=NEVER_FIRES in
        # form=lif, as an LI node without Threshold in form=exact)
        "head_reset": _head_reset(body),
        "runtime": _IMPORT_NOTES[form],  # the key .nir files have always had for how to import them
        "max_spikes_per_step": 1,
        "env_action": f"deterministic u = mean; the env applies a = {head.action_bound:g}*tanh(u)",
        "neuron_model": (
            "snntorch.Leaky per step: reset_t = H(v_{t-1} - thr); v_t = beta*v_{t-1} + I_t - thr*reset_t;"
            " s_t = H(v_t - thr); membranes start at 0"
        ),
    }


_READOUT_WHERE = {
    "lif": "the membrane of node 'lif_out' after step T (the graph output is its spikes, unused)",
    "exact": "the graph output after step T",
    "norse": "the pre-reset membrane of node 'lif_out' after step T (Norse's state v + thr * its spikes)",
    "rockpool": "the synaptic current of node 'lif_out' after step T (= its pre-reset membrane; an LI: its output)",
}
# how each form's importer must be run (nothing else is needed to fly the policy)
_IMPORT_NOTES = {
    "lif": "snnTorch import_from_nir; then every Leaky to reset_mechanism='subtract', reset_delay=True",
    "exact": "any NIR reader of Affine/LI/Threshold/Linear with a cycle delivered one step later",
    "norse": "norse.torch.from_nir(graph, dt=metadata['dt'], reset_method=norse reset_subtract); one call per step",
    "rockpool": "rockpool from_nir(graph); every LIFTorch with max_spikes_per_dt=1; input [B, T, in] in one call",
}


def _leaky_params(n: int, beta: float) -> tuple[np.ndarray, np.ndarray]:
    if not 0.0 < beta < 1.0:
        raise ValueError(f"beta={beta!r} cannot be written as a NIR time constant (needs 0 < beta < 1)")
    tau = DT / (1.0 - beta)  # in float64: r * DT / tau is 1 to rounding, so NIR's input scale is exactly 1
    return np.full(n, tau), np.full(n, tau / DT)


def _head_reset(body) -> str:
    return str(getattr(body, "head_reset", "subtract"))


def _leaky_readout(body) -> bool:
    return _head_reset(body) == "none"


def _input_node(layers) -> nir.Input:
    return nir.Input(input_type=np.array([layers[0][0].shape[1]]))


def _output_node(layers) -> nir.Output:
    return nir.Output(output_type=np.array([layers[-1][0].shape[0]]))


def _lif_graph(body, layers) -> nir.NIRGraph:
    """snnTorch's exporter on the equivalent one-step Sequential; then readable names and float64 tau/r."""
    from snntorch.export_nir import export_to_nir

    with warnings_quiet():
        raw = export_to_nir(_snntorch_sequential(body, layers), torch.zeros(1, layers[0][0].shape[1]), ignore_dims=[0])
    names = [f"fc{i + 1}" if k % 2 == 0 else f"lif{i + 1}" for i in range(len(layers)) for k in range(2)]
    names[-2:] = ["fc_out", "lif_out"]
    if sorted(raw.nodes) != sorted(["input", "output", *map(str, range(len(names)))]):
        raise RuntimeError(f"unexpected graph from snntorch.export_nir: nodes {sorted(raw.nodes)}")
    nodes = {"input": _input_node(layers)}
    for idx, name in enumerate(names):
        node = raw.nodes[str(idx)]
        if isinstance(node, nir.LIF):
            tau, r = _leaky_params(node.v_threshold.shape[0], body.beta)
            node = nir.LIF(tau=tau, r=r, v_leak=node.v_leak, v_threshold=node.v_threshold, v_reset=node.v_reset)
        nodes[name] = node
    nodes["output"] = _output_node(layers)
    order = ["input", *names, "output"]
    return nir.NIRGraph(nodes=nodes, edges=list(zip(order, order[1:])))


def _snntorch_sequential(body, layers) -> torch.nn.Sequential:
    """One step of the body as snnTorch modules: Linear + Leaky per layer."""
    import snntorch as snn

    mods = []
    for i, (w, b) in enumerate(layers):
        lin = torch.nn.Linear(w.shape[1], w.shape[0])
        lin.weight.data, lin.bias.data = torch.from_numpy(w.copy()), torch.from_numpy(b.copy())
        n, last = w.shape[0], i == len(layers) - 1
        # a leaky-integrator read-out as a LIF that never fires: the largest float32 threshold (inf would make
        # snnTorch's reset term 0 * inf = NaN)
        thr = NEVER_FIRES if last and _leaky_readout(body) else body.threshold
        mods += [
            lin,
            snn.Leaky(beta=torch.full((n,), body.beta), threshold=torch.full((n,), thr), init_hidden=True, output=last),
        ]
    return torch.nn.Sequential(*mods)


def _exact_graph(body, layers) -> nir.NIRGraph:
    nodes = {"input": _input_node(layers)}
    edges, prev = [], "input"
    for i, (w, b) in enumerate(layers):
        n, s = w.shape[0], ("_out" if i == len(layers) - 1 else str(i + 1))
        tau, r = _leaky_params(n, body.beta)
        thr = np.full(n, body.threshold, dtype=np.float32)
        nodes[f"fc{s}"] = nir.Affine(weight=w, bias=b)
        nodes[f"mem{s}"] = nir.LI(tau=tau, r=r, v_leak=np.zeros(n))
        edges.append((prev, f"fc{s}"))
        edges.append((f"fc{s}", f"mem{s}"))
        if s == "_out" and _leaky_readout(body):
            break  # a leaky-integrator read-out: no threshold, no reset
        nodes[f"spk{s}"] = nir.Threshold(threshold=thr)
        nodes[f"reset{s}"] = nir.Linear(weight=np.diag(-thr))
        edges += [(f"mem{s}", f"spk{s}"), (f"spk{s}", f"reset{s}"), (f"reset{s}", f"mem{s}")]
        prev = f"spk{s}"
    nodes["output"] = _output_node(layers)
    edges.append(("mem_out", "output"))
    return nir.NIRGraph(nodes=nodes, edges=edges)


def export_actor_to_nir(actor, form: str = "lif") -> nir.NIRGraph:
    """The spiking actor (from ``make_actor``) as a NIR graph, read-out described in ``graph.metadata``."""
    require_nir()
    _check_form(form)
    head = _policy_head(actor)
    body = head.body
    layers = _layers(body)
    if form in ("lif", "exact"):
        graph = (_lif_graph if form == "lif" else _exact_graph)(body, layers)
    else:
        from uav_snn_rl.export import nir_runtime_forms

        build = nir_runtime_forms.norse_graph if form == "norse" else nir_runtime_forms.rockpool_graph
        graph = build(layers, body.beta, body.threshold, _leaky_readout(body))
    graph.metadata = readout_metadata(head, form)
    return graph


def write_nir(actor, path, form: str = "lif", metadata: dict | None = None) -> Path:
    """Write the actor's graph to ``path``; ``metadata`` adds entries (export_checkpoint: the task, as JSON)."""
    path = Path(path)
    graph = export_actor_to_nir(actor, form)
    graph.metadata.update(metadata or {})
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        nir.write(path, graph)
    except OSError as exc:
        raise OSError(f"cannot write {str(path)!r} ({exc})") from None
    return path


# ---------------------------------------------------------------------------------------------------- import


@contextlib.contextmanager
def warnings_quiet():
    """Silence the prints and deprecation warnings snnTorch's/nirtorch's NIR code emits."""
    import warnings

    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        yield


def to_snntorch(graph, restore_reset: bool = True) -> torch.nn.Module:
    """Import a ``form=lif`` graph (or its path) with snnTorch's ``import_from_nir``.

    snnTorch 1.0 imports every NIR LIF as ``Leaky(reset_mechanism="zero", reset_delay=False)`` (NIR's
    reset-to-``v_reset``). With ``restore_reset`` each Leaky is switched to the trained subtract reset with
    ``reset_delay=True``, which reproduces the actor exactly.
    """
    require_nir()
    import snntorch as snn
    from snntorch.import_nir import import_from_nir

    if not isinstance(graph, nir.NIRGraph):
        graph = nir.read(graph)
    with warnings_quiet():
        net = import_from_nir(graph)
    if restore_reset:
        for m in net.modules():
            if isinstance(m, snn.Leaky):
                m.reset_mechanism = "subtract"  # the property also updates reset_mechanism_val
                m.state_function = m._base_sub  # chosen in __init__ from the mechanism, so set it too
                m.reset_delay = True
    return net


def run_snntorch(net: torch.nn.Module, obs: torch.Tensor, num_steps: int, membrane_node: str = "lif_out"):
    """Run an imported network ``num_steps`` steps with the same input; the final membrane of ``membrane_node``."""
    import snntorch as snn

    for m in net.modules():
        if isinstance(m, snn.Leaky):
            m.mem = torch.zeros(0)  # fresh state: a Leaky re-zeros a membrane of the wrong shape
    state = None
    with torch.no_grad():
        for _ in range(num_steps):
            _, state = net(obs, state)
    return getattr(net, membrane_node).mem


def action_from_membrane(m: torch.Tensor, metadata: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, std) of the policy from the output membrane, as the graph metadata prescribes."""
    a, b = int(metadata["action_dim"]), float(metadata["action_bound"])
    mean = b * torch.tanh(m[..., :a]) if bool(metadata["squash_mean"]) else m[..., :a]
    lo, hi = float(metadata["min_std"]), float(metadata["max_std"])
    std = (torch.nn.functional.softplus(m[..., a:]) + lo).clamp(lo, hi)
    return mean, std


def export_checkpoint(checkpoint: str, out: str = "policy.nir", form: str = "lif") -> Path:
    """Load a training checkpoint's actor and write it to ``out``; ValueError/CheckpointError on bad input."""
    from uav_snn_rl.checkpoint import load_checkpoint

    _check_form(form)
    name = (load_checkpoint(checkpoint).get("model_config") or {}).get("name", "snn")
    if name != "snn":
        raise ValueError(f"only spiking actors can be exported: checkpoint {checkpoint!r} has model {name!r}")
    from uav_snn_rl.policy import load_actor

    actor, spec, data = load_actor(checkpoint)
    task = dataclasses.asdict(spec.task)
    # the task the policy flies (the env's parameters, level and body), so the graph alone can be flown
    extra = {"env_config": json.dumps(dict(data["env_config"])), "task_config": json.dumps(task)}
    extra["body"] = spec.body
    extra["observation"] = OBSERVATION_NOTE
    return write_nir(actor, out, form, extra)
