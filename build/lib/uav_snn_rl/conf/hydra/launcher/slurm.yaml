# SLURM sweeps: Hydra's submitit launcher, one SLURM job (array task) per sweep job.
#   uav-snn-train -m +sweep=default hydra/launcher=slurm hydra.launcher.partition=cpu
# Every field of hydra_plugins.hydra_submitit_launcher.config.SlurmQueueConf can be overridden the same way
# (partition, account, qos, additional_parameters, setup, array_parallelism, ...).
defaults:
  - submitit_slurm

timeout_min: 720  # one 3000-episode paper run, with room to spare
cpus_per_task: 2
mem_gb: 8
tasks_per_node: 1
nodes: 1
