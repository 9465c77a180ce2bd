"""Evaluation: batched policy evaluation, baseline controllers, spike and energy metrics."""

from uav_snn_rl.evaluation.evaluate import evaluate, wilson

__all__ = ["evaluate", "wilson"]
