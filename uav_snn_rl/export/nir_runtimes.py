"""Run an exported ``.nir`` policy in another neuromorphic runtime: Norse 1.1 or Rockpool 3.1.

Each runtime reads the graph with its own ``from_nir`` and runs it with its own neuron modules; nothing of ours
computes a membrane. Per decision the runtime gets the observation as the same input for ``T`` steps; the read-out
(the output layer's pre-reset membrane after step ``T``) and the hidden layers' spike trains come from the
runtime's own state and outputs. The graph must be the form written for that runtime's importer
(``uav-snn-export-nir ... form=norse|rockpool``, see :mod:`uav_snn_rl.export.nir_runtime_forms`). "NIR runtime"
throughout (``uav-snn-eval nir_runtime=``): a bare "runtime" is the speed-switch group (``uav_snn_rl/runtime.py``).

    net = load_nir_runtime("policy_norse.nir", "norse")
    m, trains = net(obs)            # obs [B, F] -> output membranes [B, 2a], hidden spike trains [[B, T, N_l]]
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import torch

from uav_snn_rl.envs.refusals import require
from uav_snn_rl.export.nir_export import MissingDependencyError, require_nir, warnings_quiet

NIR_RUNTIMES = ("norse", "rockpool")
# the package each runtime needs, and how to install it (Norse declares torchvision, which it does not import
# for NIR and whose wheel fails to load beside torch 2.13.0 CPU: install it without dependencies)
NIR_RUNTIME_PACKAGES = {"norse": "norse", "rockpool": "rockpool"}
NIR_RUNTIME_INSTALL = {
    "norse": 'pip install --no-deps "norse==1.1.0" (its torchvision requirement is unused and breaks beside torch)',
    "rockpool": 'pip install "uav-snn-rl[deploy]"',
}


class NirFileError(ValueError):
    """A .nir file that cannot be read as an exported policy: one line naming the problem."""


def check_nir_runtime(name: str) -> None:
    """ValueError for an unknown runtime name; MissingDependencyError (with the install line) if not installed."""
    require(name in NIR_RUNTIMES, "nir_runtime", name, f"one of {', '.join(NIR_RUNTIMES)}")
    require_nir()
    try:
        importlib.import_module(NIR_RUNTIME_PACKAGES[name])
    except ImportError:
        raise MissingDependencyError(
            f"nir_runtime={name} needs {name}, not installed: {NIR_RUNTIME_INSTALL[name]}"
        ) from None


def read_policy_graph(path):
    """The NIR graph of an exported policy, its metadata checked; NirFileError on a bad file."""
    import nir

    path = Path(path)
    if not path.is_file():
        raise NirFileError(f"nir={str(path)!r}: no such file")
    try:
        graph = nir.read(path)
    except Exception as exc:  # h5py/nir raise OSError, KeyError, ValueError, TypeError... on a corrupt file
        raise NirFileError(f"nir={str(path)!r} is not a readable NIR file ({type(exc).__name__}: {exc})") from None
    meta = dict(getattr(graph, "metadata", None) or {})
    if meta.get("producer") != "uav_snn_rl.export.nir_export" or "num_steps" not in meta:
        raise NirFileError(f"nir={str(path)!r} is not a policy written by uav-snn-export-nir (no read-out metadata)")
    return graph, meta


def metadata_json(meta: dict, key: str) -> dict | None:
    """A JSON-valued metadata entry (env_config, task_config) as a dict, None if absent."""
    value = meta.get(key)
    return None if value is None else json.loads(str(value))


def graph_shape(graph) -> tuple[int, int]:
    """(input features, output width) from the graph's Input and Output nodes."""
    inp = int(graph.nodes["input"].input_type["input"][0])
    out = int(graph.nodes["output"].output_type["output"][0])
    return inp, out


class NirRuntimePolicy:
    """An exported policy run by a runtime: ``obs [B, F] -> (m [B, 2a], hidden spike trains [B, T, N_l])``.

    Attributes: ``name`` (the runtime), ``metadata``, ``net`` (the runtime's own module), ``in_features``,
    ``hidden_sizes``, ``head_spikes`` (a firing output layer's spike train ``[B, T, 2a]`` of the last call, from
    the runtime's own outputs; None for a leaky-integrator head); :meth:`nonzero_fanouts` reads the runtime's
    weight modules.
    """

    def __init__(self, name: str, graph, meta: dict):
        self.name, self.metadata, self.graph = name, meta, graph
        self.num_steps, self.threshold = int(meta["num_steps"]), float(meta["threshold"])
        self.leaky_head = str(meta.get("head_reset")) == "none"
        self.in_features, self.out_features = graph_shape(graph)
        self.hidden = sorted(k for k in graph.nodes if k.startswith("lif") and k != "lif_out")
        with warnings_quiet():
            self.net = _norse_import(graph, meta) if name == "norse" else _rockpool_import(graph)
        self.hidden_sizes = [int(graph.nodes[f"fc{k[3:]}"].weight.shape[0]) for k in self.hidden]
        self._next = [f"fc{k[3:]}" for k in self.hidden[1:]] + ["fc_out"]  # the layer each hidden layer feeds
        self.head_spikes = None

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor):
        if obs.shape[-1] != self.in_features:
            raise ValueError(f"the graph reads {self.in_features} features, got observations of {obs.shape[-1]}")
        run = _run_norse if self.name == "norse" else _run_rockpool
        with warnings_quiet():
            m, trains, head = run(self, obs.reshape(-1, self.in_features).float())
        self.head_spikes = None if self.leaky_head else head
        return m, trains

    def nonzero_fanouts(self) -> list[torch.Tensor]:
        """Per hidden layer, each neuron's non-zero outgoing weights in the runtime's own weight module."""
        return [_nonzero_fanout(self.net.get_submodule(name)) for name in self._next]


def _nonzero_fanout(mod) -> torch.Tensor:
    w = mod.weight.detach()
    # torch.nn.Linear (Norse): [out, in]; Rockpool's LinearTorch: [in, out]
    return (w != 0).sum(0) if isinstance(mod, torch.nn.Linear) else (w != 0).sum(1)


def _norse_import(graph, meta):
    from norse.torch import from_nir
    from norse.torch.functional.reset import reset_subtract

    if meta.get("form") != "norse":
        raise _form_error("norse", meta)
    return from_nir(graph, ignore_warnings=True, reset_method=reset_subtract, dt=float(meta["dt"]))


def _rockpool_import(graph):
    from rockpool.nn.modules.torch import LIFTorch
    from rockpool.nn.modules.torch.nir import from_nir

    if graph.metadata.get("form") != "rockpool":
        raise _form_error("rockpool", graph.metadata)
    net = from_nir(graph)
    for mod in net.modules():
        if isinstance(mod, LIFTorch):
            mod.max_spikes_per_dt = torch.tensor(1.0)  # one spike per step, as ours (the metadata says so)
    return net


def _form_error(name: str, meta: dict) -> NirFileError:
    return NirFileError(
        f"nir_runtime={name} reads graphs of form={name}, this one is form={meta.get('form')!r}: "
        f"write it with uav-snn-export-nir checkpoint=PATH out=OUT form={name}"
    )


def _run_norse(rt: NirRuntimePolicy, obs: torch.Tensor):
    """T calls of Norse's graph executor (one per step, its recurrent edges one step late)."""
    state, trains, head = None, [[] for _ in rt.hidden], []
    for _ in range(rt.num_steps):
        _, state = rt.net(obs, state)
        for i, name in enumerate(rt.hidden):
            trains[i].append(state.cache[name])
        head.append(state.cache["lif_out"])
    v = state.state["lif_out"][0][1].v  # CubaLIF state: (synapse state, LIF state); v after the reset
    m = v if rt.leaky_head else v + rt.threshold * state.cache["lif_out"]  # the pre-reset membrane
    return m, [torch.stack(t, dim=1) for t in trains], torch.stack(head, dim=1)


def _run_rockpool(rt: NirRuntimePolicy, obs: torch.Tensor):
    """One call of Rockpool's graph with the input held for T steps (Rockpool modules loop over time inside)."""
    from rockpool.nn.modules.torch import LIFTorch

    for mod in rt.net.modules():
        if hasattr(mod, "reset_state") and mod is not rt.net:
            mod.reset_state()  # Rockpool keeps batch element 0's final state between calls
    head = rt.net.get_submodule("lif_out")
    if isinstance(head, LIFTorch):
        head._record = True  # what LIFTorch.evolve(record=True) sets: its synaptic current is our membrane
    _, state = rt.net(obs[:, None, :].expand(-1, rt.num_steps, -1).contiguous())
    trains = [state.cache[name] for name in rt.hidden]
    if isinstance(head, LIFTorch):
        m = head._record_dict["isyn"][:, -1, :, 0]
        head._record = False
    else:
        m = state.cache["lif_out"][:, -1]
    return m, trains, state.cache["lif_out"]  # a LIFTorch head's output: its spikes (an LI head's: m)


def load_nir_runtime(path, name: str) -> NirRuntimePolicy:
    """The exported policy at ``path`` run by runtime ``name``; ValueError/NirFileError/MissingDependencyError."""
    check_nir_runtime(name)
    graph, meta = read_policy_graph(path)
    if meta.get("form") != name:
        raise _form_error(name, meta)
    try:
        return NirRuntimePolicy(name, graph, meta)
    except (KeyError, AttributeError, RuntimeError, TypeError) as exc:
        raise NirFileError(f"nir={str(path)!r}: {name} cannot build this graph ({type(exc).__name__}: {exc})") from None
