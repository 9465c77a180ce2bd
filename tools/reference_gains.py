#!/usr/bin/env python
"""The quadrotor reference controller with other gains: how an airframe's gains were chosen (docs/task.md).

Flies ``uav-snn-eval policy=pd``'s deterministic episodes (seed 0, a level's held-out ranges) with
``QuadrotorPlanner(env, **gains)`` instead of the body's own gains, one line per gain set and level.

    python tools/reference_gains.py --body x500 --tasks paper offsets                      # the body's gains
    python tools/reference_gains.py --body x500 --tasks paper offsets --gains "{}"         # the Crazyflie's
    python tools/reference_gains.py --body x500 --tasks full --gains "max_tilt=30,kv=2,a_lat=1" "max_tilt=35"
"""

from __future__ import annotations

import argparse

import torch


def parse_gains(text: str) -> dict:
    """``"max_tilt=30,kv=2"`` -> {"max_tilt": 30.0, "kv": 2.0}; ``"{}"`` -> {} (QuadrotorPlanner's defaults).
    Every key must be a gain of ``QuadrotorPlanner`` and every value a number, else one line names the item."""
    import inspect

    from uav_snn_rl.evaluation.baselines import QuadrotorPlanner

    known = [k for k in inspect.signature(QuadrotorPlanner).parameters if k != "env"]
    text = text.strip()
    if text in ("", "{}"):
        return {}
    out = {}
    for item in text.split(","):
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or key not in known:
            raise SystemExit(f"error: gains {item!r} is invalid: must be KEY=VALUE with KEY one of {', '.join(known)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise SystemExit(f"error: gains {item!r} is invalid: {value!r} is not a number") from None
    return out


def main(argv=None) -> None:
    from uav_snn_rl.envs import EnvSpec
    from uav_snn_rl.envs.bodies import body_of
    from uav_snn_rl.envs.quadrotor import Quadrotor
    from uav_snn_rl.evaluation import evaluate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", default="x500", help="a quadrotor body (body=NAME)")
    ap.add_argument("--tasks", nargs="+", default=["paper", "offsets"], help="tracks: paper or a level")
    ap.add_argument("--gains", nargs="*", default=None, help='gain sets, "KEY=V,KEY=V" or "{}" (default: the body\'s)')
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args(argv)
    body = body_of(args.body)
    if not isinstance(body, Quadrotor):
        raise SystemExit("error: --body must be a quadrotor (the point mass's planners have no gains here)")
    torch.set_num_threads(1)
    for gains in [body.reference] if args.gains is None else [parse_gains(g) for g in args.gains]:
        airframe = Quadrotor(body.p, name=body.name, reference=gains)  # the same body, other reference gains
        for task in args.tasks:
            spec = EnvSpec(task=None if task == "paper" else task, ranges="heldout", body=airframe)
            out = evaluate("pd", spec, episodes=args.episodes, seed=0, trajectories=0)
            failures = {k: v for k, v in out["events"].items() if v and k != "success"}
            print(
                f"{gains or 'defaults'}  {task:8s} {100 * out['success_rate']:5.1f}%  "
                f"steps {out['mean_steps_success']:.0f}  {failures}",
                flush=True,
            )


if __name__ == "__main__":
    main()
