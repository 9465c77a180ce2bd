"""``uav-snn-qat CHECKPOINT OUT.pt``: quantisation-aware fine-tuning of a checkpoint's actor for int8 weights.

Writes OUT.pt: the checkpoint with the fine-tuned actor (float weights whose int8 rounding is the policy it
learned; ``uav_snn_rl/export/qat.py``); evaluate it as any checkpoint, e.g. ``uav-snn-eval checkpoint=OUT.pt
quantize=int8``, or export it.
"""

from __future__ import annotations

import argparse
import sys
import time

# the options of export.qat.finetune_int8 (its defaults apply when one is not given)
OPTIONS = {
    "rounds": (int, "rounds of distillation on the int8 student's own states (default 4)"),
    "episodes": (int, "episodes flown per round on the level's training ranges (default 256)"),
    "steps": (int, "Adam steps per round (default 150)"),
    "lr": (float, "Adam's learning rate (default 1e-4)"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uav-snn-qat", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="a training checkpoint (RUN/checkpoints/final.pt)")
    parser.add_argument("out", help="where to write the fine-tuned checkpoint")
    for name, (kind, text) in OPTIONS.items():
        parser.add_argument(f"--{name}", type=kind, help=text)
    args = parser.parse_args(argv)
    options = {k: getattr(args, k) for k in OPTIONS if getattr(args, k) is not None}

    import torch

    from uav_snn_rl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from uav_snn_rl.export.qat import finetune_int8
    from uav_snn_rl.policy import load_actor

    torch.set_num_threads(1)
    torch.manual_seed(0)
    start = time.time()
    try:
        actor, spec, _ = load_actor(args.checkpoint)  # the checkpoint's own env: its level and body
        tuned, history = finetune_int8(actor, spec, **options)
        raw = load_checkpoint(args.checkpoint)
        raw["actor"] = tuned.state_dict()
        raw["qat"] = {"source": args.checkpoint, **options, "mse_before_after_each_round": history}
        save_checkpoint(args.out, raw)
    except (CheckpointError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"mean squared env-action difference to float32, before/after each round: {history}")
    print(f"wrote {args.out} ({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
