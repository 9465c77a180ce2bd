"""Returns/advantages and the PPO loss wiring."""

from uav_snn_rl.objectives.returns import (
    MonteCarloReturn,
    NormalizedReturns,
    RunningAdvantageNorm,
    discounted_returns,
    normalize_advantage,
)

__all__ = ["MonteCarloReturn", "NormalizedReturns", "RunningAdvantageNorm", "discounted_returns", "normalize_advantage"]
