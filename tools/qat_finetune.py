"""Quantisation-aware fine-tuning of a checkpoint's actor for int8 weights (uav_snn_rl/export/qat.py).

    python tools/qat_finetune.py CHECKPOINT OUT.pt [rounds=4] [episodes=256] [steps=150] [lr=1e-4]

Writes OUT.pt: the checkpoint with the fine-tuned actor (float weights whose int8 rounding is the policy it
learned); evaluate it as any checkpoint, e.g. ``uav-snn-eval checkpoint=OUT.pt quantize=int8``, or export it.
"""

from __future__ import annotations

import sys
import time

import torch


def main(argv: list[str]) -> None:
    from uav_snn_rl.checkpoint import load_checkpoint, save_checkpoint
    from uav_snn_rl.export.qat import finetune_int8
    from uav_snn_rl.policy import checkpoint_task, load_actor

    if len(argv) < 2:
        sys.exit(__doc__)
    src, out, opts = argv[0], argv[1], dict(a.split("=", 1) for a in argv[2:])
    kw = {k: (float(v) if k == "lr" else int(v)) for k, v in opts.items()}
    torch.set_num_threads(1)
    torch.manual_seed(0)
    actor, params, data = load_actor(src)
    start = time.time()
    tuned, history = finetune_int8(actor, params, checkpoint_task(data), **kw)
    raw = load_checkpoint(src)
    raw["actor"] = tuned.state_dict()
    raw["qat"] = {"source": src, **kw, "mse_before_after_each_round": history}
    save_checkpoint(out, raw)
    print(f"mean squared env-action difference to float32, before/after each round: {history}")
    print(f"wrote {out} ({time.time() - start:.0f} s)")


if __name__ == "__main__":
    main(sys.argv[1:])
