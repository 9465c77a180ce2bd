# @package _global_
# The main comparison: the paper protocol (experiment=paper: one env, one episode per update, 3000
# episodes, curriculum 60 -> 20) for seeds 0-4, spiking actor-critic vs ANN baseline (10 jobs).
#   make sweep SWEEP=default          # = uav-snn-train -m +sweep=default
#   uav-snn-aggregate multirun/default/<date>   # table and curves over seeds
defaults:
  - override /hydra/launcher: local  # joblib, 2 jobs at a time; hydra/launcher=slurm for a cluster

resume: auto  # run again with the same hydra.sweep.dir: finished jobs skipped, killed ones resumed, the rest started
logger:
  group: default  # W&B group = the sweep's name
train:
  progress: false  # no progress bars from parallel jobs: one line per tenth of the run instead
runtime:
  threads: 1  # one torch thread per job: jobs run side by side (runtime.threads=0: torch's default)

hydra:
  sweep:
    dir: multirun/default/${now:%Y-%m-%d_%H-%M-%S}
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, sweep, resume]  # subdir: the swept keys
  sweeper:
    params:
      seed: 0,1,2,3,4
      model: snn,ann
