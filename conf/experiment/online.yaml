# @package _global_
# The paper's protocol, learned stably: one env, one PPO update on the episode just flown (no replay, no
# parallel envs), 3000 episodes, curriculum 60 -> 20 over 800 episodes, the paper's network (6-256-64, T=20,
# LIF) and its hyperparameters except where a line below says why. Only the update and the actor's read-out
# change. Measured on seeds 0-4 against the paper protocol, with an ablation of every line: docs/results.md,
# "Online preset".
defaults:
  - override /collector: episode
  - override /curriculum: paper
experiment_name: online
model:
  head_reset: none         # read-out: heads as leaky integrators (the fast preset's reason: firing heads pin the
  squash_mean: false       # mean near the threshold) and an unsquashed mean (0.7*tanh twice caps the thrust)
algorithm:
  advantage_stats: running # normalise by moving moments over ~100 episodes, not by this episode's own: a flight
                           # that beat the critic keeps a positive advantage instead of half of it turning negative
  reward_scale: 0.01       # returns of -50..+470 become -0.5..4.7 for the critic's squared error and its clipped
                           # gradient; the seed-0 ablation found no effect (95.9% / 97.2% without it)
  target_kl: 0.01          # stop an episode's epochs once the policy moved (k3 KL > 0.01): 10 full-batch epochs
                           # on ~40 steps moved it by KL 0.1-0.2 (clipfrac 0.45) and runs collapsed
  lr_schedule: linear      # lrs fall to 0 over the 3000 episodes: late updates refine instead of undoing
  actor_lr: 5.0e-5         # small steps, so the KL stop ends an update near its target instead of past it
                           # (two full-batch steps at 2e-4 reached k3 KL 0.02-0.04 and seed 0 collapsed; the
                           # seed-0 ablation: 3e-4 ends as well but falls to 68% rolling after the curriculum)
  final_max_std: 0.2       # the std cap falls linearly from 1.0 to 0.2: the learned std stayed at 0.37-0.39, so
                           # flights missed on noise alone; a fixed cap of 0.3 from the start left seed 2 unable
                           # to find the first opening
train:
  eval_every: 100          # a 1000-episode deterministic evaluation every 100 updates (eval_history.csv; ~1 s
                           # each, not counted as training time): the learning curve of the flown policy
