# @package _global_
# Ablation of the online preset (experiment=online): each job removes one of its changes (conf/online_ablation/),
# full keeps them all; seeds 0-4 (40 jobs; ARGS="seed=0,1" for fewer).
#   make sweep SWEEP=ablate_online          # = uav-snn-train -m +sweep=ablate_online
#   uav-snn-aggregate multirun/ablate_online/<date>   # table and curves over seeds
defaults:
  - override /experiment: online
  - override /hydra/launcher: local  # joblib, 2 jobs at a time; hydra/launcher=slurm for a cluster

resume: auto  # run again with the same hydra.sweep.dir: finished jobs skipped, killed ones resumed, the rest started
logger:
  group: ablate_online  # W&B group = the sweep's name
train:
  progress: false  # no progress bars from parallel jobs: one line per tenth of the run instead
runtime:
  threads: 1  # one torch thread per job: jobs run side by side (runtime.threads=0: torch's default)

hydra:
  sweep:
    dir: multirun/ablate_online/${now:%Y-%m-%d_%H-%M-%S}
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, sweep, resume]  # subdir: the swept keys
  sweeper:
    params:
      seed: 0,1,2,3,4
      +online_ablation: full,paper_readout,learned_std,batch_advantage,no_reward_scale,no_kl_stop,constant_lr,paper_lr
