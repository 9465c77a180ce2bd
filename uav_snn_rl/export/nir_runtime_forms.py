"""The two export forms written for other runtimes' NIR importers: ``form=norse`` and ``form=rockpool``.

Our neuron (snnTorch ``Leaky``, subtract reset, ``reset_delay=True``) per step::

    v_t = beta * v_{t-1} + I_t - thr * s_{t-1}        s_t = H(v_t - thr)

Norse 1.1 and Rockpool 3.1 both reset by subtraction *at once* and decay the reset membrane afterwards
(``v_t = beta * (v_{t-1} - thr * s_{t-1}) + I_t``), which subtracts ``beta * thr`` where we subtract ``thr``.
Neither importer reads NIR ``LI``/``Threshold`` nodes (our ``form=exact``), and each reads a ``CubaLIF`` with its
own time-step convention. These forms choose the graph's parameters so that each importer, read as it is, runs
our neuron step for step; the missing ``(1 - beta) * thr`` of the reset is a recurrent edge from each layer's
spikes back to its own input (delivered one step later, as NIR cycles are read).

``form=norse``: per layer ``Affine -> CubaLIF`` and ``CubaLIF -> Linear(-(1-beta)*thr) -> CubaLIF``.
    Norse's ``from_nir(graph, dt=metadata["dt"], reset_method=reset_subtract)`` runs a CubaLIF as an Euler step:
    ``syn += dt/tau_syn * (-syn + w_in x)``, ``v += dt/tau_mem * (-v + r syn)``. With ``tau_syn = dt`` the synapse
    passes its input through, and ``tau_mem = dt/(1-beta)``, ``r = tau_mem/dt`` give ``v <- beta v + x``.
``form=rockpool``: per layer ``Affine -> {CubaLIF + recurrent Linear}`` (a 4-node subgraph: Rockpool maps it to one
    ``LIFTorch`` with ``w_rec``). Rockpool derives ``dt = tau_mem / (1 + r)`` and decays by ``exp(-dt/tau)``; its
    synaptic current adds the input and then decays (``isyn = beta_syn * (isyn + x)``) and its membrane adds the
    synaptic current. With ``r`` close to -1 the membrane decay ``exp(-dt/tau_mem)`` is exactly 0 and ``tau_syn``
    makes ``beta_syn = beta``: the synaptic current *is* our membrane, fed ``x / beta`` (the Affine weights and
    biases divided by beta) and ``-thr/beta`` per own spike of the step before. The membrane then equals the
    synaptic current (pre-reset, as ours). A leaky-integrator output layer is an ``LI`` node (Rockpool's
    ``ExpSynTorch``, same update, integer ``tau``). Rockpool emits ``floor(v/thr)`` spikes per step unless its
    ``max_spikes_per_dt`` is 1 (not a NIR parameter: the metadata says so, and the adapter sets it). Rockpool
    fires at ``v >= thr``, we (and Norse) at ``v > thr``: its ``v_threshold`` is the next float32 above ``thr``,
    so the two comparisons agree on every float32 membrane (its own reset of the membrane state is multiplied by
    the zero membrane decay, and the reset edge keeps ``-thr/beta``).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import nir
except ImportError:  # nir_export.require_nir says what to install
    nir = None

NIR_RUNTIME_FORMS = ("norse", "rockpool")
NEVER_FIRES = float(np.finfo(np.float32).max)  # the threshold of an output layer that never fires
NORSE_DT = 1e-4  # the time step of form=norse (metadata "dt"): the same unit as form=lif's
ROCKPOOL_R = -1.0 + 1e-3  # dt = tau_mem/(1+r) = 1000 tau_mem: exp(-dt/tau_mem) = exp(-1000) = 0 in float32
ROCKPOOL_TAU_MEM = 1e-3  # so Rockpool's dt is 1.0
ROCKPOOL_LI_TAU = 1000.0  # an integer (Rockpool's LI import casts tau to int); dt follows from r


def _layer_names(i: int, n_layers: int) -> str:
    return "_out" if i == n_layers - 1 else str(i + 1)


def norse_graph(layers, beta: float, thr: float, never_fires: bool) -> nir.NIRGraph:
    """``form=norse``; ``never_fires``: the output layer is a leaky integrator (threshold float32 max)."""
    tau_mem = NORSE_DT / (1.0 - beta)
    nodes = {"input": nir.Input(input_type=np.array([layers[0][0].shape[1]]))}
    edges, prev = [], "input"
    for i, (w, b) in enumerate(layers):
        n, s = w.shape[0], _layer_names(i, len(layers))
        last = i == len(layers) - 1
        t = NEVER_FIRES if last and never_fires else thr
        nodes[f"fc{s}"] = nir.Affine(weight=w, bias=b)
        nodes[f"lif{s}"] = nir.CubaLIF(
            tau_syn=np.full(n, NORSE_DT),
            tau_mem=np.full(n, tau_mem),
            r=np.full(n, tau_mem / NORSE_DT),
            v_leak=np.zeros(n),
            v_threshold=np.full(n, t, dtype=np.float32),
            v_reset=np.zeros(n),
            w_in=np.ones(n),
        )
        edges += [(prev, f"fc{s}"), (f"fc{s}", f"lif{s}")]
        if not (last and never_fires):
            nodes[f"rec{s}"] = nir.Linear(weight=np.diag(np.full(n, -(1.0 - beta) * thr, dtype=np.float32)))
            edges += [(f"lif{s}", f"rec{s}"), (f"rec{s}", f"lif{s}")]
        prev = f"lif{s}"
    nodes["output"] = nir.Output(output_type=np.array([layers[-1][0].shape[0]]))
    edges.append((prev, "output"))
    return nir.NIRGraph(nodes=nodes, edges=edges)


def rockpool_threshold(thr: float) -> np.float32:
    """Rockpool's threshold for our ``v > thr``: it fires at ``v >= threshold``, so the next float32 above."""
    return np.nextafter(np.float32(thr), np.float32(np.inf))


def _rockpool_layer(n: int, beta: float, thr: float) -> nir.NIRGraph:
    """One firing layer as Rockpool's recurrent-LIF subgraph (input, CubaLIF, recurrent Linear, output)."""
    dt = ROCKPOOL_TAU_MEM / (1.0 + ROCKPOOL_R)
    lif = nir.CubaLIF(
        tau_syn=np.full(n, dt / -math.log(beta)),
        tau_mem=np.full(n, ROCKPOOL_TAU_MEM),
        r=np.full(n, ROCKPOOL_R),
        v_leak=np.zeros(n),
        v_threshold=np.full(n, rockpool_threshold(thr), dtype=np.float32),
        v_reset=np.zeros(n),
        w_in=np.ones(n),
    )
    rec = nir.Linear(weight=np.diag(np.full(n, -thr / beta, dtype=np.float32)))
    nodes = {"input": nir.Input(input_type=np.array([n])), "lif": lif, "rec": rec}
    nodes["output"] = nir.Output(output_type=np.array([n]))
    edges = [("input", "lif"), ("lif", "rec"), ("rec", "lif"), ("lif", "output")]
    return nir.NIRGraph(nodes=nodes, edges=edges)


def rockpool_graph(layers, beta: float, thr: float, never_fires: bool) -> nir.NIRGraph:
    """``form=rockpool``; ``never_fires``: the output layer is a leaky integrator (an LI node)."""
    nodes = {"input": nir.Input(input_type=np.array([layers[0][0].shape[1]]))}
    edges, prev = [], "input"
    for i, (w, b) in enumerate(layers):
        n, s = w.shape[0], _layer_names(i, len(layers))
        scale = np.float32(1.0 / beta)
        nodes[f"fc{s}"] = nir.Affine(weight=(w * scale).astype(np.float32), bias=(b * scale).astype(np.float32))
        if i == len(layers) - 1 and never_fires:
            tau = np.full(n, ROCKPOOL_LI_TAU)
            r = np.full(n, -1.0 / math.log(beta) - 1.0)  # Rockpool: dt = tau/(1+r), so exp(-dt/tau) = beta
            nodes[f"lif{s}"] = nir.LI(tau=tau, r=r, v_leak=np.zeros(n))
        else:
            nodes[f"lif{s}"] = _rockpool_layer(n, beta, thr)
        edges += [(prev, f"fc{s}"), (f"fc{s}", f"lif{s}")]
        prev = f"lif{s}"
    nodes["output"] = nir.Output(output_type=np.array([layers[-1][0].shape[0]]))
    edges.append((prev, "output"))
    return nir.NIRGraph(nodes=nodes, edges=edges)
