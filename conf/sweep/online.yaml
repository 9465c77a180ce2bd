# @package _global_
# The online preset (experiment=online: one env, one update per episode, 3000 episodes) for seeds 0-4,
# spiking actor-critic vs ANN baseline (10 jobs); the paper protocol's counterpart is SWEEP=default.
#   make sweep SWEEP=online          # = uav-snn-train -m +sweep=online
#   uav-snn-aggregate multirun/online/<date>   # table and curves over seeds
defaults:
  - override /experiment: online
  - override /hydra/launcher: local  # joblib, 2 jobs at a time; hydra/launcher=slurm for a cluster

resume: auto  # run again with the same hydra.sweep.dir: finished jobs skipped, killed ones resumed, the rest started
logger:
  group: online  # W&B group = the sweep's name
train:
  progress: false  # no progress bars from parallel jobs: one line per tenth of the run instead
runtime:
  threads: 1  # one torch thread per job: jobs run side by side (runtime.threads=0: torch's default)

hydra:
  sweep:
    dir: multirun/online/${now:%Y-%m-%d_%H-%M-%S}
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, sweep, resume]  # subdir: the swept keys
  sweeper:
    params:
      seed: 0,1,2,3,4
      model: snn,ann
