# @package _global_
# The quadrotor benchmark (issue 28; docs/results.md, "Quadrotor"): the quadrotor preset (imitation of the
# reference controller, then PPO, 600k frames) on the paper layout and on two levels, SNN and ANN, seeds 0-2
# (18 jobs); each run's final evaluation flies 1000 episodes (a level's held-out ranges) with the geometric
# reference controller and random beside it.
#   make sweep SWEEP=quadrotor                               # = uav-snn-train -m +sweep=quadrotor
#   uav-snn-aggregate --task-table multirun/quadrotor/<date> --train-ranges
# The first table (PPO alone) was the fast preset at 1M frames:
#   make sweep SWEEP=quadrotor ARGS="experiment=fast body=quadrotor train.max_frames=1000000 train.eval_every=4"
defaults:
  - override /experiment: quadrotor
  - override /hydra/launcher: local  # joblib, 2 jobs at a time

resume: auto  # the same hydra.sweep.dir again: finished jobs skipped, killed ones resumed
logger:
  group: quadrotor
train:
  progress: false
  video: 0
runtime:
  threads: 1  # one torch thread per job: jobs run side by side

hydra:
  sweep:
    dir: multirun/quadrotor/${now:%Y-%m-%d_%H-%M-%S}
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, sweep, resume]
  sweeper:
    params:
      task: paper,offsets,full
      seed: 0,1,2
      model: snn,ann
