# @package _global_
# The online preset with the paper's advantage normalisation: over this episode alone.
algorithm:
  advantage_stats: batch
