# @package _global_
# The online preset on unscaled rewards (the paper's).
algorithm:
  reward_scale: 1.0
