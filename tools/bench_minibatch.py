"""Minibatch sampling of one fast-preset update (16,384 frames, 4 epochs of 4,096): our index slices of the
batch (training/ppo.py) against TorchRL's ReplayBuffer + LazyTensorStorage + SamplerWithoutReplacement, in the
same run. Prints ms per update for each, twice, interleaved.

    .venv/bin/python tools/bench_minibatch.py
"""

from __future__ import annotations

import logging
import time

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

N, MB, EPOCHS = 16384, 4096, 4


def batch() -> TensorDict:
    f = torch.randn
    return TensorDict(
        {
            "observation": f(N, 6),
            "action": f(N, 3),
            "loc": f(N, 3),
            "scale": f(N, 3),
            "action_log_prob": f(N),
            "advantage": f(N, 1),
            "value_target": f(N, 1),
            "state_value": f(N, 1),
            "next": {"reward": f(N, 1), "observation": f(N, 6), "done": torch.zeros(N, 1, dtype=torch.bool)},
        },
        [N],
    )


def index_slices(td: TensorDict) -> None:
    for _ in range(EPOCHS):
        order = torch.randperm(N)
        for start in range(0, N, MB):
            td[order[start : start + MB]]


def replay_buffer(td: TensorDict) -> None:
    rb = ReplayBuffer(storage=LazyTensorStorage(N), sampler=SamplerWithoutReplacement(), batch_size=MB)
    rb.extend(td)
    for _ in range(EPOCHS * (N // MB)):
        rb.sample()


def main() -> None:
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    td = batch()
    for fn in (index_slices, replay_buffer, index_slices, replay_buffer):
        t0 = time.perf_counter()
        for _ in range(20):
            fn(td)
        print(f"{fn.__name__:>14}: {(time.perf_counter() - t0) / 20 * 1e3:.1f} ms per update")


if __name__ == "__main__":
    main()
