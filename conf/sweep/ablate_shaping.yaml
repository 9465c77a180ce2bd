# @package _global_
# Ablation of the reward shaping: env=default vs env=no_shaping (progress, alignment, stability and
# corridor terms set to 0; the env's own terms kept), on the paper protocol for seeds 0-4 (10 jobs).
#   make sweep SWEEP=ablate_shaping          # = uav-snn-train -m +sweep=ablate_shaping
#   uav-snn-aggregate multirun/ablate_shaping/<date>   # table and curves over seeds
defaults:
  - override /hydra/launcher: local  # joblib, 2 jobs at a time; hydra/launcher=slurm for a cluster

resume: auto  # run again with the same hydra.sweep.dir: finished jobs skipped, killed ones resumed, the rest started
logger:
  group: ablate_shaping  # W&B group = the sweep's name
train:
  progress: false  # no progress bars from parallel jobs: one line per tenth of the run instead
runtime:
  threads: 1  # one torch thread per job: jobs run side by side (runtime.threads=0: torch's default)

hydra:
  sweep:
    dir: multirun/ablate_shaping/${now:%Y-%m-%d_%H-%M-%S}
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, sweep, resume]  # subdir: the swept keys
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: default,no_shaping
