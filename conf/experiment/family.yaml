# @package _global_
# The task family's preset (issue 26): the fast preset on a level, with what the generalisation ablation kept
# (docs/results.md, "Generalisation"). Training draws only from the
# level's training ranges; the periodic and final evaluations fly its held-out ranges. No lever is on yet: over
# 3 seeds the privileged critic held out 84.5% on offsets at 1M frames against the fast preset's 84.1%.
#   uav-snn-train experiment=family task=offsets          # any level: offsets, shapes, corridor, wind, full
defaults:
  - override /collector: vector
  - override /curriculum: none
  - override /task: offsets  # the level; task=NAME picks another (shapes, corridor, wind, full)
experiment_name: family
seed: 0
model:
  head_reset: none         # the fast preset's read-out (leaky-integrator heads, unsquashed mean)
  squash_mean: false
algorithm:
  epochs: 4                # the fast preset's update
  minibatch_size: 4096
  actor_lr: 2.0e-3
  critic_lr: 2.0e-3
  entropy_coeff: 0.0
train:
  episodes: 1000000        # the frame budget ends the run
  max_frames: 2000000      # issue 26's budget per job: more frames is what has helped so far (results.md)
  eval_every: 4            # a held-out evaluation (1000 episodes) every 4 updates (65,536 frames)
  eval_ranges: heldout
  checkpoint_every: 2000
