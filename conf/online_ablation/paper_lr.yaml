# @package _global_
# The online preset with the paper's actor learning rate, 3e-4 (the KL stop and the schedules stay).
algorithm:
  actor_lr: 3.0e-4
