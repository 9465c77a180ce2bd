# @package _global_
# The online preset with constant learning rates (the paper's).
algorithm:
  lr_schedule: constant
