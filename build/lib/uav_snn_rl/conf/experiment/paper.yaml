# @package _global_
# The paper's protocol (section 3.9): one env, one complete episode per update, 3000 episodes, seed 7,
# curriculum 60 -> 20 over 800 episodes.
defaults:
  - override /collector: episode
  - override /curriculum: paper
experiment_name: paper
seed: 7
train:
  episodes: 3000
