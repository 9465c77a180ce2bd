"""Fly an exported ``.nir`` policy in another (NIR) runtime through our env, beside the PyTorch policy on the same
episodes; optionally with int8 weights (and, for our own actor, 16-bit fixed-point states). What
``uav-snn-eval policy=nir nir=PATH nir_runtime=NAME [checkpoint=PATH] [quantize=int8]`` runs; prints nothing.

Every row flies the same deterministic episodes (same seed, same start states and layouts). Per row: success,
flight length, spikes per layer per decision (counted from the row's own spike trains) and the energy estimate;
for a runtime also the synaptic operations per decision counted inside it (its spikes times the fan-out of the
runtime's own weight modules) and, with ``checkpoint``, the largest difference between the runtime's env action
and the float32 PyTorch policy's on every observation the runtime flew.

Spike for spike the runtimes equal our actor up to float32 rounding (docs/deploy.md), so with ``checkpoint`` a row
also says which decisions had a spike that differs (hidden layers, and a firing head's), the largest action
difference over the decisions without one, and for a runtime in float32 how far from the threshold our membrane
was at each *primary* differing spike: one whose inputs (the layer below up to that step, its own spikes before)
all agree, so that only rounding can have made it differ. Spikes that differ after a primary one are its effects.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch.nn import functional

from uav_snn_rl.envs import EnvSpec
from uav_snn_rl.envs.refusals import require
from uav_snn_rl.evaluation.evaluate import EVAL_EPISODES, SpikeLayout, evaluate_act
from uav_snn_rl.export.nir_export import action_from_membrane
from uav_snn_rl.export.nir_runtimes import NirFileError, NirRuntimePolicy, load_nir_runtime, metadata_json
from uav_snn_rl.export.quantize import FixedPointBody, check_quantize, quantize_graph
from uav_snn_rl.models.factory import TRAINS_KEY
from uav_snn_rl.models.lif import lif_over_time
from uav_snn_rl.runfiles import EVAL_JSON

DEPLOY_JSON = EVAL_JSON  # uav-snn-eval policy=nir writes its rows to RUN/eval.json as every evaluation does


class _Act:
    """A deterministic policy for :func:`evaluate_act`: ``net(obs) -> (m, trains)``, the mean action as the
    graph's metadata prescribes; with ``reference`` (a ``GaussianPolicyHead``) it tracks the largest env-action
    difference to it over the live rows, the spikes that differ and (``margins``) how close to the threshold our
    membrane was where a primary one differs."""

    def __init__(self, net, meta: dict, reference=None, margins: bool = False):
        self.net, self.meta, self.reference, self.margins = net, meta, reference, margins
        self.bound = float(meta["action_bound"])
        self.max_diff, self.decisions, self.neuron_spikes, self.active = 0.0, 0, None, None
        self.diff_sum, self.diff_n, self.flips = 0.0, 0, None
        self.flip_decisions, self.max_diff_no_flip, self.head_flips = 0, 0.0, None
        self.primary_flips, self.margin_ulp = 0, 0

    def __call__(self, td):
        obs = td["observation"]
        m, trains = self.net(obs)
        mean, _ = action_from_membrane(m, self.meta)
        td["action"] = mean
        for i, t in enumerate(trains):
            td[(TRAINS_KEY, f"layer{i + 1}")] = t
        # the rows still flying: an ended row stays ended (as evaluate's own count of decisions)
        live = torch.ones(obs.shape[0], dtype=torch.bool) if self.active is None else self.active
        if "done" in td.keys():
            live = live & ~td["done"].squeeze(-1)
        self.active = live
        self._count(trains, live)
        if self.reference is not None:
            self._compare(obs, mean, trains, live)
        return td

    @torch.no_grad()
    def _compare(self, obs, mean, trains, live) -> None:
        """Against the PyTorch policy on the same observations: env-action differences and spikes that differ."""
        ref, _, _, ref_trains = self.reference(obs, return_trains=True)
        diff = (self.bound * (torch.tanh(mean) - torch.tanh(ref))).abs()[live]
        if diff.numel():
            self.max_diff = max(self.max_diff, float(diff.max()))
            self.diff_sum, self.diff_n = self.diff_sum + float(diff.sum()), self.diff_n + diff.numel()
        flips = [int((r.movedim(0, -2)[live] != t[live]).sum()) for r, t in zip(ref_trains, trains)]
        self.flips = flips if self.flips is None else [a + b for a, b in zip(self.flips, flips)]
        ours = [r.movedim(0, -2) for r in ref_trains]  # [B, T, N] as the net's
        differ = [r != t for r, t in zip(ours, trains)]
        head = getattr(self.net, "head_spikes", None)
        if head is not None:  # a firing head the net reports: ours from the same reference spikes
            ours.append(self._head_spikes(ref_trains[-1]).movedim(0, -2))
            differ.append(ours[-1] != head)
            self.head_flips = (self.head_flips or 0) + int(differ[-1][live].sum())
        flipped = live & torch.stack([d.flatten(1).any(-1) for d in differ]).any(0)
        row_diff = (self.bound * (torch.tanh(mean) - torch.tanh(ref))).abs().amax(-1)
        if (live & ~flipped).any():
            self.max_diff_no_flip = max(self.max_diff_no_flip, float(row_diff[live & ~flipped].max()))
        self.flip_decisions += int(flipped.sum())
        if self.margins and flipped.any():
            self._margins(obs[flipped], [r[flipped] for r in ours], [d[flipped] for d in differ])

    def _head_currents(self, spikes: torch.Tensor) -> torch.Tensor:
        return functional.linear(spikes, *self.reference.body._head_weights())

    def _head_spikes(self, last_hidden: torch.Tensor) -> torch.Tensor:
        """Our firing head's spike train [T, B, H] from the last hidden layer's [T, B, N]."""
        body = self.reference.body
        current = self._head_currents(last_hidden)
        return lif_over_time(current, body.num_steps, body.beta, body.threshold, body.spike_fn)[0]

    def _margins(self, obs, ours, differ) -> None:
        """Primary differing spikes of these rows and our membrane's distance from the threshold there (float32
        ulp): each layer's membranes recomputed from our own spikes of the layer below."""
        body = self.reference.body
        layers = [body.hidden[0], *body.hidden[1:], self._head_currents][: len(ours)]
        thr = torch.tensor(body.threshold, dtype=torch.float32).view(torch.int32).long()
        inputs_agree = torch.ones(ours[0].shape[:2], dtype=torch.bool)  # [b, T]: the layer's input up to step t
        for i, (layer, d) in enumerate(zip(layers, differ)):
            own_before = d.long().cumsum(1) - d.long()  # this neuron's differing spikes before step t
            primary = d & (own_before == 0) & inputs_agree[..., None]
            if primary.any():
                mem = _membranes(layer(obs) if i == 0 else layer(ours[i - 1]), body, constant=i == 0)
                ulp = (mem.view(torch.int32).long() - thr).abs()[primary]
                self.primary_flips += int(primary.sum())
                self.margin_ulp = max(self.margin_ulp, int(ulp.max()))
            inputs_agree = d.flatten(2).any(-1).long().cummax(1).values == 0

    def _count(self, trains, live) -> None:
        """Spikes per neuron over the live rows' decisions (for the synaptic operations counted per synapse)."""
        counts = [t[live].sum(dim=(0, 1)) for t in trains]
        if self.neuron_spikes is not None:
            counts = [a + c for a, c in zip(self.neuron_spikes, counts)]
        self.neuron_spikes = counts
        self.decisions += int(live.sum())

    def synops(self, rt: NirRuntimePolicy) -> float:
        """Synaptic operations per decision inside the runtime: each spike of neuron j costs one operation per
        non-zero outgoing weight in the runtime's own weight module (int8 rounds some weights to 0)."""
        total = sum(float(s @ nnz.to(s.dtype)) for s, nnz in zip(self.neuron_spikes, rt.nonzero_fanouts()))
        return total / max(self.decisions, 1)


def _membranes(current: torch.Tensor, body, constant: bool) -> torch.Tensor:
    """Our membrane after each step [b, T, N] for a current [b, N] (``constant``) or [b, T, N]: the final
    membrane of ``lif_over_time`` run t + 1 steps (rows with a differing spike only: few)."""
    cur = current if constant else current.movedim(1, 0)
    steps = [
        lif_over_time(cur if constant else cur[: t + 1], t + 1, body.beta, body.threshold, body.spike_fn, constant)[1]
        for t in range(body.num_steps)
    ]
    return torch.stack(steps, dim=1)


class _OwnNet:
    """Our actor's body as ``obs -> (m, trains [B, T, N])`` (float32 or int8 + fixed point)."""

    def __init__(self, body):
        self.body = body

    def __call__(self, obs):
        with torch.no_grad():
            m, _, trains = self.body(obs)
        return m, [t.movedim(0, -2) for t in trains]


def _spec_of(meta: dict, path) -> EnvSpec:
    """The env an exported graph flies, from its metadata (``env_config``, ``task_config``, ``body``)."""
    env_cfg, task_cfg = metadata_json(meta, "env_config"), metadata_json(meta, "task_config")
    if env_cfg is None or task_cfg is None:
        raise NirFileError(
            f"nir={str(path)!r} does not say which task it flies (no env_config/task_config): "
            "export it from a checkpoint with uav-snn-export-nir"
        )
    return EnvSpec.from_records(env_cfg, task_cfg, {"body": meta.get("body")})


def _check_shape(rt: NirRuntimePolicy, in_features: int, meta: dict, path) -> None:
    outputs = 2 * int(meta["action_dim"])
    if (rt.in_features, rt.out_features) != (in_features, outputs):
        raise NirFileError(
            f"nir={str(path)!r} maps {rt.in_features} inputs to {rt.out_features} outputs, but its task observes "
            f"{in_features} features and its read-out needs {outputs}"
        )


def result_row(label: str, result: dict, act: _Act | None = None, rt: NirRuntimePolicy | None = None) -> dict:
    keep = ("success_rate", "success_ci95", "mean_steps", "mean_steps_success", "events", "spikes", "energy")
    row = {"policy": label, **{k: result[k] for k in keep if k in result}}
    if rt is not None and act is not None:
        row["runtime_synops_per_decision"] = act.synops(rt)
        row["runtime_decisions"] = act.decisions  # equals spikes.decisions: the same live rows
    if act is not None and act.reference is not None:
        row["max_action_diff"] = act.max_diff
        row["mean_action_diff"] = act.diff_sum / max(act.diff_n, 1)
        # per hidden layer: (neuron, step, decision) slots where this row spiked and the PyTorch policy did not, or
        # the reverse, on the same observations
        row["spike_flips"] = act.flips
        row["head_spike_flips"] = act.head_flips  # the same for a firing head (None: not compared)
        row["spike_flip_decisions"] = act.flip_decisions  # decisions with any spike that differs
        row["max_action_diff_no_flip"] = act.max_diff_no_flip  # over the decisions whose spikes all agree
        if act.margins:
            # differing spikes whose inputs all agree, and our membrane's largest distance (float32 ulp) from the
            # threshold at one: rounding-borderline when it is a few ulp
            row["primary_spike_flips"], row["spike_flip_margin_ulp"] = act.primary_flips, act.margin_ulp
    return row


def evaluate_nir(
    run_dir,
    nir: str,
    nir_runtime: str,
    checkpoint: str | None = None,
    quantize: str = "none",
    episodes: int = EVAL_EPISODES,
    seed: int = 0,
    ranges: str = "heldout",
    progress=None,
    body: str | None = None,
    task=None,
    window_size: float | None = None,
) -> dict:
    """Rows (NIR runtime float32 [, int8] [, PyTorch float32 [, PyTorch int8+fixed point]]) on the same
    episodes; writes ``run_dir/eval.json``. ``body`` None: the graph's (its metadata's ``body``; the point mass
    for graphs older than the quadrotor), else it must be that. ``task``, ``ranges``, ``window_size``: overrides
    of the graph's env (:meth:`EnvSpec.from_checkpoint`'s: applied when the graph reads it, else refused in
    one line). ValueError / NirFileError / MissingDependencyError on bad input."""
    check_quantize(quantize)
    require(episodes >= 1, "episodes", episodes, ">= 1")
    rt = load_nir_runtime(nir, nir_runtime)
    meta = rt.metadata
    stored = _spec_of(meta, nir)
    if body is not None and body != stored.body:
        raise ValueError(f"body={body!r} but nir={str(nir)!r} was exported from a policy of body={stored.body!r}")
    spec = stored.overridden(task=task, ranges=ranges, window_size=window_size)
    _check_shape(rt, spec.observation_width, meta, nir)
    reference = _reference(checkpoint, rt) if checkpoint else None
    layout = SpikeLayout(rt.in_features, tuple(rt.hidden_sizes), rt.out_features, rt.num_steps)
    fly = dict(episodes=episodes, seed=seed, progress=progress)
    rows = []
    nets = [("float32", rt)]
    if quantize == "int8":
        nets.append(("int8", NirRuntimePolicy(nir_runtime, quantize_graph(rt.graph), meta)))
    for precision, net in nets:
        act = _Act(net, meta, reference.head if reference is not None else None, margins=precision == "float32")
        result = evaluate_act(act, layout, spec, label=f"{nir_runtime} {precision}", **fly)
        rows.append(result_row(f"{nir_runtime} {precision}", result, act, net))
    if reference is not None:
        rows += _own_rows(reference, meta, layout, spec, quantize, fly)
    # eval.json keeps the key it has always had ("runtime"): readers of earlier runs still read it
    out = {"nir": str(nir), "runtime": nir_runtime, "checkpoint": checkpoint, "quantize": quantize}
    out.update(task=spec.task.name, body=spec.body, ranges=spec.ranges, episodes=episodes, seed=seed)
    out.update(window_size=spec.window_size, rows=rows, metadata=meta)
    path = Path(run_dir) / DEPLOY_JSON
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1, default=str))
    out["path"] = str(path)
    return out


def _own_rows(reference, meta, layout, spec: EnvSpec, quantize, fly) -> list[dict]:
    """The PyTorch policy itself (the checkpoint's actor, as uav-snn-eval flies it), and with int8 our neuron
    with int8 weights and 16-bit fixed-point states."""
    from uav_snn_rl.evaluation.evaluate import evaluate

    rows = [result_row("pytorch float32", evaluate("learned", spec, actor=reference.actor, **fly))]
    if quantize == "int8":
        act = _Act(_OwnNet(FixedPointBody(reference.head.body)), meta, reference.head)
        rows.append(result_row("pytorch int8", evaluate_act(act, layout, spec, label="pytorch int8", **fly), act))
    return rows


class _Reference:
    def __init__(self, actor, head):
        self.actor, self.head = actor, head


def _reference(checkpoint: str, rt: NirRuntimePolicy) -> _Reference:
    from uav_snn_rl.models import policy_head
    from uav_snn_rl.policy import load_actor

    actor, _, _ = load_actor(checkpoint)
    head = policy_head(actor)
    if head.body.hidden[0].in_features != rt.in_features:
        raise ValueError(
            f"checkpoint={checkpoint!r} reads {head.body.hidden[0].in_features} features, the graph {rt.in_features}"
        )
    return _Reference(actor, head)


def quantized_rows(checkpoint: str, spec: EnvSpec | None = None, episodes: int = EVAL_EPISODES, seed: int = 0):
    """``uav-snn-eval checkpoint=PATH quantize=int8``: the checkpoint's actor with int8 weights and 16-bit
    fixed-point states, as a row beside the float32 evaluation (same episodes: the same ``spec``; None: the
    checkpoint's own on its held-out ranges)."""
    from uav_snn_rl.models import SpikingBody, policy_head
    from uav_snn_rl.policy import load_actor

    actor, stored, _ = load_actor(checkpoint)
    head = policy_head(actor)
    if not isinstance(head.body, SpikingBody):
        raise ValueError(f"quantize=int8 needs a spiking actor: checkpoint {checkpoint!r} is an ANN")
    spec = stored.overridden(ranges="heldout") if spec is None else spec
    stored.check_policy_reads(spec)
    meta = {"action_dim": head.action_dim, "action_bound": head.action_bound, "squash_mean": head.squash_mean}
    meta.update(min_std=head.min_std, max_std=head.max_std)
    act = _Act(_OwnNet(FixedPointBody(head.body)), meta, head)
    result = evaluate_act(act, SpikeLayout.of(head.body), spec, label="pytorch int8", episodes=episodes, seed=seed)
    return [result_row("pytorch int8", result, act)]
