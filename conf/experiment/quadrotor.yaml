# @package _global_
# The quadrotor's preset (issue 28): the family preset (imitation, then PPO, 600k frames) with body=quadrotor,
# on any track, the paper's included (its reference controller flies every track; docs/results.md, "Quadrotor").
# What earned its place (seed 0): PPO alone at 1M frames held out 35-46% on offsets (the reference 100%);
# four DAgger rounds from the reference held out 99.5%; PPO after them at actor lr 2e-4 swung offsets between
# 87 and 99.5% as the flights shortened (final 88.7%), at 5e-5 held it (99.3%; full not run), at 1e-4
# held offsets (98.5%) and lifted full from 30% to 56% in the same frames.
#   uav-snn-train experiment=quadrotor task=offsets       # any track: paper, offsets, shapes, corridor, wind, full
defaults:
  - family
body: quadrotor
experiment_name: quadrotor
algorithm:
  actor_lr: 1.0e-4         # PPO fine-tunes the imitated actor (see above for 2e-4 and 5e-5)
