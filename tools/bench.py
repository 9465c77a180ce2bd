#!/usr/bin/env python
"""Speed of the pieces that cost: actor inference, fast-preset training throughput, paper-protocol episodes.

    python tools/bench.py                     # table (make bench)
    python tools/bench.py --json              # one JSON object, e.g. {"snn_actions_per_s_b4096": ...}
    python tools/bench.py --quick             # shorter measurements
    python tools/bench.py --compile           # also torch.compile'd inference (one-time compile reported)
    python tools/bench.py --family            # only: SNN fast-preset training frames/s on `full` / on the paper task
    python tools/bench.py --memory membrane adaptive   # only: training cost per frame with model.memory, over none

The training figures carry a roofline: ``snn_train_roofline_fraction`` is the SNN's fast-preset training
throughput in dense-equivalent FLOPs (:func:`snn_update_flops_per_frame`) over the host's float32 matmul rate at
the same shapes, measured in the same run (``host_matmul_gflops``); ``snn_update_roofline_fraction`` the same
for one PPO update alone (``snn_update_s``), printed beside the batch's firing rates (``snn_firing_rate_layer*``)
and the SNN/ANN time ratio per update (``snn_ann_update_time_ratio``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type

from uav_snn_rl.models import make_actor, network_body

BATCHES = (1, 256, 4096)
UPDATE_FRAMES = 16384  # the fast preset's frames per batch (conf/collector/vector.yaml), one update's data
# a training run that only trains: no logger, progress bar, report or final evaluation
QUIET = ["logger=none", "train.progress=false", "train.report=false", "train.final_eval=false"]


def model_cfg(name: str):
    return type("ModelCfg", (), {"name": name})()


def actions_per_second(
    name: str, batch: int, seconds: float, compiled: bool = False, kernel: str = "auto", inference: str | None = None
) -> tuple[float, float]:
    """(actions/s, one-time compile seconds) of the deterministic actor at a batch size."""
    torch.manual_seed(0)
    runtime = {"kernel": kernel} if inference is None else {"kernel": kernel, "inference": inference}
    actor = make_actor(model_cfg(name), **runtime)  # inference: else the default (row-by-row "event")
    body = network_body(actor)
    compile_s = 0.0
    if compiled:
        if hasattr(body, "use_compilable_surrogate"):
            body.use_compilable_surrogate()
        body.forward = torch.compile(body.forward, dynamic=False)
    td = TensorDict({"observation": torch.randn(batch, 6)}, [batch])
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        t0 = time.perf_counter()
        actor(td.clone())
        compile_s = time.perf_counter() - t0 if compiled else 0.0
        for _ in range(3):
            actor(td.clone())
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            actor(td.clone())
            n += 1
        dt = time.perf_counter() - t0
    return n * batch / dt, compile_s


def compose_config(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    import uav_snn_rl.training.config  # noqa: F401  (registers the schema)
    from uav_snn_rl.conf import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=[*overrides, *QUIET])


def train_frames_per_second(name: str, frames: int, task: str = "paper", extra: tuple[str, ...] = ()) -> float:
    """Frames/s of the fast preset's training loop (collection + update, no evaluation) on ``task``; ``extra``:
    more overrides (``model.memory=membrane``)."""
    from uav_snn_rl.training.trainer import Trainer

    overrides = ["experiment=fast", f"model={name}", f"train.max_frames={frames}", "train.eval_every=0"]
    cfg = compose_config([*overrides, f"task={task}", *extra])
    with tempfile.TemporaryDirectory() as d:
        trainer = Trainer(cfg, d)
        summary = trainer.run()
    return summary["frames"] / summary["wall_time_s"]


def family_ratio(frames: int, rounds: int) -> dict[str, float]:
    """Issue 26's lever 7: the SNN's fast-preset training frames/s on `full` over the paper task's, in
    interleaved rounds of one process (the median of each), so both see the same machine."""
    rates: dict[str, list[float]] = {"paper": [], "full": []}
    for _ in range(rounds):
        for task in rates:
            rates[task].append(train_frames_per_second("snn", frames, task))
    med = {task: sorted(v)[len(v) // 2] for task, v in rates.items()}
    out = {f"snn_fast_train_frames_per_s_{task}": v for task, v in med.items()}
    out["snn_train_full_over_paper"] = med["full"] / med["paper"]
    return out


def memory_cost(variants: list[str], frames: int, rounds: int) -> dict[str, float]:
    """Issue 36's cost: the SNN's fast-preset training seconds per frame with each ``model.memory`` variant over
    the memoryless net's (the same T, kernel and batch), in interleaved rounds of one process (the median of
    each), so all see the same machine; the memoryless rate beside them (the host's figure)."""
    from uav_snn_rl.models.config import MEMORY

    unknown = [v for v in variants if v not in MEMORY or v == "none"]
    if unknown:
        raise SystemExit(f"--memory: {unknown[0]!r} is not a memory variant; choose from {', '.join(MEMORY[1:])}")
    rates: dict[str, list[float]] = {v: [] for v in ("none", *variants)}
    for _ in range(rounds):
        for v in rates:
            rates[v].append(train_frames_per_second("snn", frames, extra=(f"model.memory={v}",)))
    med = {v: sorted(r)[len(r) // 2] for v, r in rates.items()}
    out = {"snn_fast_train_frames_per_s_memory_none": med["none"]}
    out.update({f"snn_memory_{v}_cost_per_frame_over_none": med["none"] / med[v] for v in variants})
    return out


def update_seconds(name: str, repeats: int = 3) -> dict[str, float]:
    """One fast-preset PPO update (4 epochs x 4 minibatches of 4096, actor and critic) on one collected batch of
    16,384 frames: the fastest of ``repeats`` (each on a copy of the same batch); for the SNN also the actor's
    firing rates in that batch (spikes per neuron and step, per hidden layer)."""
    from uav_snn_rl.models.factory import SPIKES_KEY
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose_config(["experiment=fast", f"model={name}", "train.max_frames=16384", "train.eval_every=0"])
    with tempfile.TemporaryDirectory() as d:
        trainer = Trainer(cfg, d)
        batch = trainer.make_collector().collect_one()
        best = float("inf")
        for _ in range(repeats):
            copy = batch.clone()
            t0 = time.perf_counter()
            trainer.update(copy)
            best = min(best, time.perf_counter() - t0)
    out = {f"{name}_update_s": best}
    if SPIKES_KEY in batch.keys():
        body = trainer.parts.agent.actor_body
        per_step = batch.get(SPIKES_KEY).reshape(-1, len(body.num_hidden_neurons)).mean(0) / body.num_steps
        for i, (rate, n) in enumerate(zip(per_step.tolist(), body.num_hidden_neurons), start=1):
            out[f"{name}_firing_rate_layer{i}"] = rate / n
    return out


def paper_protocol(episodes: int) -> dict[str, float]:
    """The paper protocol's first ``episodes`` episodes: seconds per episode (after the first, which holds
    the one-time compile of the env step), the first episode's seconds, steps per episode."""
    import csv

    from uav_snn_rl.runfiles import EPISODES_CSV
    from uav_snn_rl.training.trainer import Trainer

    cfg = compose_config(["experiment=paper", f"train.episodes={episodes}"])
    with tempfile.TemporaryDirectory() as d:
        summary = Trainer(cfg, d).run()
        with open(f"{d}/{EPISODES_CSV}", newline="") as f:
            rows = list(csv.DictReader(f))
    wall = [float(r["wall_time"]) for r in rows]
    return {
        "paper_s_per_episode": (wall[-1] - wall[0]) / (len(wall) - 1),
        "paper_first_episode_s": wall[0],
        "paper_steps_per_episode": summary["frames"] / summary["episodes"],
    }


def inference_rates(secs: float, compiled: bool) -> dict[str, float]:
    """Actions/s per network and batch size (SNN also layer by layer and with the pure-torch LIF loop)."""
    out: dict[str, float] = {}
    for name in ("snn", "ann"):
        for b in BATCHES:
            out[f"{name}_actions_per_s_b{b}"], _ = actions_per_second(name, b, secs)
            if name == "snn":  # layer-by-layer inference (the same bits); the pure-torch LIF loop for comparison
                out[f"snn_actions_per_s_b{b}_dense"], _ = actions_per_second(name, b, secs, inference="dense")
                out[f"snn_actions_per_s_b{b}_torch_kernel"], _ = actions_per_second(name, b, secs, kernel="torch")
            if compiled:
                rate_c, comp = actions_per_second(name, b, secs, compiled=True)
                out[f"{name}_actions_per_s_b{b}_compiled"] = rate_c
                out[f"{name}_compile_s_b{b}"] = comp
        out[f"{name}_ms_per_action_b1"] = 1e3 / out[f"{name}_actions_per_s_b1"]
    out["snn_ms_per_action_b1_dense"] = 1e3 / out["snn_actions_per_s_b1_dense"]
    return out


def matmul_flops_per_s(seconds: float, T: int = 20, batch: int = 4096, n1: int = 256, n2: int = 64) -> float:
    """The host's float32 matmul rate at the SNN update's shapes: layer 2's forward ``[T*B, n1] @ [n1, n2]``,
    its input gradient ``[T*B, n2] @ [n2, n1]`` and weight gradient ``[n1, T*B] @ [T*B, n2]``, in turn."""
    a, w, g = torch.randn(T * batch, n1), torch.randn(n1, n2), torch.randn(T * batch, n2)
    products = (lambda: a @ w, lambda: g @ w.t(), lambda: a.t() @ g)
    for p in products:  # warm-up
        p()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for p in products:
            p()
        n += 1
    return n * 3 * 2 * T * batch * n1 * n2 / (time.perf_counter() - t0)


def snn_update_flops_per_frame(T: int = 20, n1: int = 256, n2: int = 64, epochs: int = 4) -> float:
    """Dense-equivalent FLOPs one fast-preset frame costs in the SNN update: per epoch, per network (actor
    and critic), layer 2's three T x 256 x 64 products (forward, input gradient, weight gradient), 2 FLOPs a
    multiply-add. The heads (64 x 6 and 64 x 1) and the first layer (6 x 256, once per decision) add under 10%
    and are left out; so is collection (one no-grad actor forward per frame)."""
    return epochs * 2 * 3 * 2 * T * n1 * n2


def roofline(train_frames_per_s: float, seconds: float, update_s: float | None = None) -> dict[str, float]:
    """The SNN's training throughput in dense-equivalent FLOPs over the host's matmul rate: of the whole
    training loop (collection + update) and, given one update's seconds, of the update alone."""
    peak = matmul_flops_per_s(seconds)
    per_frame = snn_update_flops_per_frame()
    out = {
        "host_matmul_gflops": peak / 1e9,
        "snn_update_mflop_per_frame": per_frame / 1e6,
        "snn_train_roofline_fraction": train_frames_per_s * per_frame / peak,
    }
    if update_s is not None:
        out["snn_update_roofline_fraction"] = UPDATE_FRAMES * per_frame / update_s / peak
    return out


def _family_table(out: dict[str, float]) -> str:
    return "\n".join(f"{k:<48} {v:>12,.2f}" for k, v in out.items())


def print_table(out: dict[str, float]) -> None:
    print(f"{'measure':<36}{'value':>16}")
    for k, v in out.items():
        print(f"{k:<36}{v:>16,.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="short measurements (CI smoke run)")
    ap.add_argument("--compile", action="store_true", help="also measure torch.compile'd inference")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--no-tune-malloc", action="store_true", help="leave glibc's mmap threshold (the trainer tunes it)")
    ap.add_argument("--family", action="store_true", help="only the SNN's training rate on `full` against the paper's")
    ap.add_argument(
        "--memory", nargs="+", metavar="VARIANT", help="only: training cost per frame of these model.memory variants"
    )
    args = ap.parse_args()
    if not args.no_tune_malloc:
        from uav_snn_rl.runtime import tune_malloc

        tune_malloc()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.family or args.memory:
        frames, rounds = (16384, 1) if args.quick else (65536, 3)
        out = memory_cost(args.memory, frames, rounds) if args.memory else family_ratio(frames, rounds)
        print(json.dumps({k: round(v, 4) for k, v in out.items()}) if args.json else _family_table(out))
        return
    out = inference_rates(0.5 if args.quick else 2.0, args.compile)
    for name in ("snn", "ann"):
        out[f"{name}_fast_train_frames_per_s"] = train_frames_per_second(name, 16384 if args.quick else 65536)
        out.update(update_seconds(name, 1 if args.quick else 3))
    out["snn_ann_update_time_ratio"] = out["snn_update_s"] / out["ann_update_s"]
    # the fraction of the host's dense float32 rate the SNN update runs at (same run, so hosts compare)
    out.update(roofline(out["snn_fast_train_frames_per_s"], 0.5 if args.quick else 2.0, out["snn_update_s"]))
    n_ep = 5 if args.quick else 100
    out.update(paper_protocol(n_ep))
    out["paper_episodes_measured"] = n_ep
    if args.json:
        print(json.dumps({k: round(v, 4) for k, v in out.items()}))
    else:
        print_table(out)


if __name__ == "__main__":
    main()
