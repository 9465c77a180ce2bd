"""Whether training's fused first layer (``lif_spike_linear``) earns its C code: one fast-preset actor update
step (minibatch 4096, T=20, 6-256-64 body, Gaussian head, clipped PPO surrogate, backward, fused Adam) with
the fused layer and layer by layer (``lif_layer`` + ``spike_linear``), interleaved in one process.

    python tools/bench_fused_layer.py [--threads N] [--repeats R]
"""

from __future__ import annotations

import argparse
import platform
import time

import torch

from uav_snn_rl.models.spiking import GaussianPolicyHead, SpikingBody


def _host() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def update_step_seconds(repeats: int) -> dict[bool, list[float]]:
    """Seconds per update step, fused (True) and layer by layer (False), in alternating order."""
    torch.manual_seed(0)
    body = SpikingBody(hidden=(256, 64), head_sizes=(3, 3), num_steps=20, head_reset="none", kernel="native")
    actor = GaussianPolicyHead(body, squash_mean=False)
    opt = torch.optim.Adam(actor.parameters(), lr=2e-3, fused=True)
    obs, adv = torch.randn(4096, 6) * 1.5, torch.randn(4096)
    with torch.no_grad():
        dist = torch.distributions.Normal(*actor(obs)[:2])
        action = dist.sample()
        old_logp = dist.log_prob(action).sum(-1)

    def step(fused: bool) -> float:
        t0 = time.perf_counter()
        # asking for the spike trains selects the layer-by-layer path (the fused layer never stores layer 1's)
        loc, scale = actor(obs, return_trains=not fused)[:2]
        ratio = (torch.distributions.Normal(loc, scale).log_prob(action).sum(-1) - old_logp).exp()
        loss = -torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0

    step(True), step(False)  # warm-up
    times = {True: [], False: []}
    for i in range(repeats):
        for fused in (True, False) if i % 2 == 0 else (False, True):
            times[fused].append(step(fused))
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    times = update_step_seconds(args.repeats)
    print(f"host: {_host()}, {torch.get_num_threads()} thread(s), torch {torch.__version__}")
    median = {}
    for fused, name in ((True, "fused"), (False, "layer by layer")):
        ts = sorted(times[fused])
        median[fused] = ts[len(ts) // 2]
        print(
            f"{name:14s} median {median[fused] * 1e3:6.1f} ms  min {ts[0] * 1e3:6.1f} ms  "
            f"(all: {' '.join(f'{t * 1e3:.0f}' for t in times[fused])})"
        )
    print(
        f"layer by layer / fused: {median[False] / median[True]:.2f}x (medians), "
        f"{min(times[False]) / min(times[True]):.2f}x (minima)"
    )


if __name__ == "__main__":
    main()
