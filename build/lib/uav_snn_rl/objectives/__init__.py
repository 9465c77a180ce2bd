"""Returns/advantages and the PPO loss wiring."""

from uav_snn_rl.objectives.returns import MonteCarloReturn, discounted_returns, normalize_advantage

__all__ = ["MonteCarloReturn", "discounted_returns", "normalize_advantage"]
