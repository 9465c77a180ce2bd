# @package _global_
# The online preset without the KL early stop: all 10 of the paper's epochs on every episode.
algorithm:
  target_kl: 0.0
