"""Spike metrics and the energy estimate per decision (paper section 3.8; the convention SNN papers use).

Energy is an ESTIMATE, not a measurement: synaptic operations (SynOps = input spikes x fan-out) at
0.9 pJ per accumulate, against multiply-accumulates (MACs) at 4.6 pJ (45 nm CMOS figures, Horowitz 2014).
The first layer's input is real-valued, so it is counted as MACs (once per decision: the input current is
constant over the T steps). The ANN of the same shape does every layer as MACs.

    E_snn = 4.6 pJ * (in * h1) + 0.9 pJ * sum_l (spikes of layer l per decision * fan-out of layer l)
    E_ann = 4.6 pJ * (in * h1 + h1 * h2 + ... + h_last * outputs)
"""

from __future__ import annotations

import math

import torch

E_MAC_PJ = 4.6
E_AC_PJ = 0.9
ENERGY_FORMULA = (
    "E_snn = 4.6 pJ * (in*h1) [first layer as MACs, once per decision] + 0.9 pJ * sum_l spikes_l * fanout_l; "
    "E_ann = 4.6 pJ * sum_l fan_in_l * fan_out_l. 45 nm figures; an estimate, not a measurement."
)


def layer_sizes(in_features: int, hidden, outputs: int) -> list[int]:
    return [in_features, *hidden, outputs]


def energy_per_decision(spikes_per_layer: list[float] | None, in_features: int, hidden, outputs: int) -> dict:
    """Energy in pJ per decision; ``spikes_per_layer`` is the mean spike count of each hidden layer."""
    sizes = layer_sizes(in_features, hidden, outputs)
    macs_ann = sum(a * b for a, b in zip(sizes, sizes[1:]))
    out = {"ann_macs": macs_ann, "ann_pj_per_decision": E_MAC_PJ * macs_ann, "formula": ENERGY_FORMULA}
    if spikes_per_layer is not None:
        first_macs = sizes[0] * sizes[1]
        fanouts = sizes[2:]
        synops = sum(s * f for s, f in zip(spikes_per_layer, fanouts))
        out.update(
            {
                "snn_first_layer_macs": first_macs,
                "snn_synops": synops,
                "snn_pj_per_decision": E_MAC_PJ * first_macs + E_AC_PJ * synops,
            }
        )
        out["ann_over_snn"] = out["ann_pj_per_decision"] / out["snn_pj_per_decision"]
    return out


class SpikeRecorder:
    """Accumulates per-layer spike statistics from the spike trains ``[T, B, N]`` of chosen decisions.

    ``step_seconds`` is the time base for firing rates in Hz (one SNN step = 1 ms by default: stated in the
    output, since the network itself has no physical time).
    """

    def __init__(self, neurons: tuple[int, ...], num_steps: int, step_seconds: float = 1e-3):
        self.neurons, self.num_steps, self.step_seconds = neurons, num_steps, step_seconds
        self.decisions = 0
        self.total = [0.0] * len(neurons)
        self.silent_steps = [0.0] * len(neurons)
        self.ever_fired = [torch.zeros(n, dtype=torch.bool) for n in neurons]
        self.counts_only = False  # add_counts was used: no per-step or per-neuron statistics

    def add(self, trains: list[torch.Tensor], mask: torch.Tensor) -> None:
        """``trains[l]``: ``[T, B, N_l]`` spikes; ``mask``: ``[B]`` decisions to count."""
        if not bool(mask.any()):
            return
        self.decisions += int(mask.sum())
        for i, s in enumerate(trains):
            s = s[:, mask]
            self.total[i] += float(s.sum())
            self.silent_steps[i] += float((s.sum(-1) == 0).sum())
            self.ever_fired[i] = self.ever_fired[i].to(s.device) | (s.sum((0, 1)) > 0)  # the trains' device

    def add_counts(self, counts: torch.Tensor, mask: torch.Tensor) -> None:
        """``counts``: ``[B, layers]`` spikes per hidden layer of each decision (a stateful actor's
        ``"actor_spikes"``, which writes no trains); ``mask``: ``[B]`` decisions to count. Without the trains
        the temporal sparsity and the silent fraction are unknown (NaN in :meth:`summary`)."""
        if not bool(mask.any()):
            return
        self.decisions += int(mask.sum())
        self.counts_only = True
        for i, total in enumerate(counts[mask].sum(0).tolist()):
            self.total[i] += total

    def summary(self) -> dict:
        out = {}
        d = max(self.decisions, 1)
        for i, n in enumerate(self.neurons):
            per_decision = self.total[i] / d
            rate = per_decision / (n * self.num_steps)
            out[f"layer{i + 1}"] = {
                "neurons": n,
                "spikes_per_decision": per_decision,
                "firing_rate_per_step": rate,
                "firing_rate_hz": rate / self.step_seconds,
                "temporal_sparsity": math.nan if self.counts_only else self.silent_steps[i] / (d * self.num_steps),
                "silent_fraction": math.nan if self.counts_only else float((~self.ever_fired[i]).float().mean()),
            }
        out["time_base"] = f"one SNN step = {self.step_seconds * 1e3:g} ms"
        out["decisions"] = self.decisions
        return out
