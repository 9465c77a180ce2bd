# @package _global_
# The paper's protocol (section 3.9): one env, one complete episode per update, 3000 episodes, seed 7,
# curriculum 60 -> 20 over 800 episodes. Seed 7 and the 3000 episodes are the schema's defaults (Config and
# TrainConfig in uav_snn_rl/training/config.py); this preset pins the collector and the curriculum.
defaults:
  - override /collector: episode
  - override /curriculum: paper
experiment_name: paper
