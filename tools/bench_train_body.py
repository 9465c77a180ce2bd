"""Whether training's row-by-row body (``native.snn_train_body``) earns its C code: one fast-preset actor update
step (minibatch 4096, T=20, 6-256-64 body, Gaussian head, clipped PPO surrogate, backward, fused Adam) through
each of the three native training paths of a two-hidden-layer body, interleaved in one process:

* ``row by row``: the whole body per row, the backward recomputing each row in cache (the default);
* ``fused layer 1``: layer 1 and its synapses fused (``lif_spike_linear``, the default before, still the path
  of bodies with more hidden layers), then layer 2 and the heads layer by layer;
* ``layer by layer``: every layer's [T, B, N] spike train and membranes in memory.

    python tools/bench_train_body.py [--threads N] [--repeats R]
"""

from __future__ import annotations

import argparse
import platform
import time

import torch
from torch.nn import functional as F

from uav_snn_rl.models import native
from uav_snn_rl.models.spiking import SpikingBody

PATHS = ("row by row", "fused layer 1", "layer by layer")


def _host() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def head_membranes(body: SpikingBody, obs: torch.Tensor, path: str) -> torch.Tensor:
    """The body's final head membranes through one training path (the same bits forward on every path)."""
    if path == "row by row":
        return body(obs)[0]
    if path == "layer by layer":  # asking for the spike trains selects the layer-by-layer path
        return body(obs, return_trains=True)[0]
    beta, thr, slope, T = body.beta, body.threshold, body.surrogate_slope, body.num_steps
    layer1, layer2 = body.hidden
    c2, _ = native.lif_spike_linear(layer1(obs), layer2.weight, layer2.bias, T, beta, thr, slope)
    s2, _ = native.lif_layer(c2, T, beta, thr, slope, False)
    return native.lif_final_forward(native.spike_linear(s2, *body._head_weights()), beta, thr, False)


def update_step_seconds(repeats: int) -> dict[str, list[float]]:
    """Seconds per update step on each path, in rotating order."""
    torch.manual_seed(0)
    body = SpikingBody(hidden=(256, 64), head_sizes=(3, 3), num_steps=20, head_reset="none", kernel="native")
    opt = torch.optim.Adam(body.parameters(), lr=2e-3, fused=True)
    obs, adv = torch.randn(4096, 6) * 1.5, torch.randn(4096)

    def policy(path: str):
        m = head_membranes(body, obs, path)
        return m[:, :3], F.softplus(m[:, 3:]) + 0.03  # the fast preset's head: unsquashed mean

    with torch.no_grad():
        dist = torch.distributions.Normal(*policy("row by row"))
        action = dist.sample()
        old_logp = dist.log_prob(action).sum(-1)

    def step(path: str) -> float:
        t0 = time.perf_counter()
        ratio = (torch.distributions.Normal(*policy(path)).log_prob(action).sum(-1) - old_logp).exp()
        loss = -torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0

    for path in PATHS:  # warm-up
        step(path)
    times: dict[str, list[float]] = {path: [] for path in PATHS}
    for i in range(repeats):
        for path in PATHS[i % 3 :] + PATHS[: i % 3]:
            times[path].append(step(path))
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
    for path in PATHS:
        ts = sorted(times[path])
        median[path] = ts[len(ts) // 2]
        print(
            f"{path:15s} median {median[path] * 1e3:6.1f} ms  min {ts[0] * 1e3:6.1f} ms  "
            f"(all: {' '.join(f'{t * 1e3:.0f}' for t in times[path])})"
        )
    for path in PATHS[1:]:
        print(
            f"{path} / row by row: {median[path] / median[PATHS[0]]:.2f}x (medians), "
            f"{min(times[path]) / min(times[PATHS[0]]):.2f}x (minima)"
        )


if __name__ == "__main__":
    main()
