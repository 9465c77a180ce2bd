# @package _global_
# The online preset without the std schedule: the learned std under the paper's cap of 1.0 throughout.
algorithm:
  final_max_std: 0.0
