"""Training: typed config, collectors, the PPO loop, checkpoints and run logging."""
