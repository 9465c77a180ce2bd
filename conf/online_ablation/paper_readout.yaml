# @package _global_
# The online preset with the paper's read-out: firing output heads and the 0.7*tanh mean.
model:
  head_reset: subtract
  squash_mean: true
