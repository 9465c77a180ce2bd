"""Evaluation: batched policy evaluation, baseline controllers, spike and energy metrics."""

from uav_snn_rl.evaluation.evaluate import evaluate

__all__ = ["evaluate"]
