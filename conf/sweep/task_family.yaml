# @package _global_
# The task-family benchmark (docs/results.md, "Task family" and "Generalisation"): the family preset
# (conf/experiment/family.yaml: imitation of the planner, then PPO, 600k frames) on every level but the
# paper's, SNN and ANN, seeds 0-2 (30 jobs); each run's final evaluation flies 1000 episodes of the level's
# held-out ranges with the layout planner and random beside it.
#   make sweep SWEEP=task_family          # = uav-snn-train -m +sweep=task_family
#   uav-snn-aggregate --task-table multirun/task_family/<date> --train-ranges   # the benchmark table
# The first table (docs/results.md, "Task family") was the fast preset at 1M frames:
#   make sweep SWEEP=task_family ARGS="experiment=fast train.max_frames=1000000 train.eval_every=2"
defaults:
  - override /experiment: family
  - override /hydra/launcher: local  # joblib, 2 jobs at a time; hydra/launcher=slurm for a cluster

resume: auto  # run again with the same hydra.sweep.dir: finished jobs skipped, killed ones resumed, the rest started
logger:
  group: task_family  # W&B group = the sweep's name
train:
  progress: false  # no progress bars from parallel jobs: one line per tenth of the run instead
  video: 0
runtime:
  threads: 1  # one torch thread per job: jobs run side by side (runtime.threads=0: torch's default)

hydra:
  sweep:
    dir: multirun/task_family/${now:%Y-%m-%d_%H-%M-%S}
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, sweep, resume]  # subdir: the swept keys
  sweeper:
    params:
      task: offsets,shapes,corridor,wind,full
      seed: 0,1,2
      model: snn,ann
