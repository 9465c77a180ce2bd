# @package _global_
# The task family's preset (issue 26): the fast preset on a level, started by imitation of the layout planner
# (docs/results.md, "Generalisation"). Training draws only from the level's training ranges; the periodic and
# final evaluations fly its held-out ranges. What earned its place (seed 0): PPO alone never brakes and held
# out 79-87% on offsets at 1M frames; four DAgger rounds (102k frames) held out 100% on offsets and 96.9% on
# full; PPO after them at the fast preset's actor lr (2e-3) sped the flights up and fell to 94.7% / 84%, at
# 2e-4 it kept them (full: 98.1% at 600k frames).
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
  actor_lr: 2.0e-4         # PPO fine-tunes the imitated actor: 2e-3 traded held-out success for speed
  critic_lr: 2.0e-3
  entropy_coeff: 0.0
imitation:
  rounds: 4                # DAgger from the layout planner: 4 x 100 steps x 256 envs = 102,400 frames
train:
  episodes: 1000000        # the frame budget ends the run
  max_frames: 600000       # imitation's frames included; issue 26 allows 2M
  eval_every: 4            # a held-out evaluation (1000 episodes) every 4 updates (65,536 frames)
  eval_ranges: heldout
  checkpoint_every: 2000
