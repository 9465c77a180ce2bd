# uav-snn-rl training config. Compose with Hydra overrides, e.g.
#   uav-snn-train seed=3 train.episodes=50 model=ann logger=csv
defaults:
  - base_config
  - env: default
  - task: paper
  - curriculum: paper
  - model: snn
  - algorithm: ppo
  - collector: episode
  - logger: wandb
  - runtime: default
  - experiment: paper
  - _self_

# body: the env's body, point_mass (the schema's default, the paper's) | quadrotor | x500 (docs/task.md "The
# quadrotor body"; experiment=quadrotor sets it). Not set here: this file comes last and would undo an experiment's.

hydra:
  help:  # --help: the groups this command reads, every setting with its one-line documentation
    template: ${uav_help:train}
  run:
    dir: outputs/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  callbacks:
    output_dir:  # a run or sweep dir that cannot be written: one line naming it, exit 2
      _target_: uav_snn_rl.cli.train.OutputDirCheck
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, logger, train.progress, resume]
