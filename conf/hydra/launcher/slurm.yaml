# SLURM sweeps: Hydra's submitit launcher, one SLURM job (array task) per sweep job.
#   uav-snn-train -m +sweep=default hydra/launcher=slurm hydra.launcher.partition=cpu
# Every field of hydra_plugins.hydra_submitit_launcher.config.SlurmQueueConf can be overridden the same way
# (partition, account, qos, additional_parameters, setup, array_parallelism, ...).
# Preempted or timed out, a job checkpoints and is requeued: SLURM sends SIGUSR2 signal_delay_s before the end,
# the trainer finishes its update and writes checkpoints/last.pt, submitit requeues the job (scontrol requeue),
# and the requeued job resumes it (resume=auto, set by every conf/sweep).
defaults:
  - submitit_slurm

timeout_min: 720  # one 3000-episode paper run, with room to spare
cpus_per_task: 2
mem_gb: 8
tasks_per_node: 1
nodes: 1
signal_delay_s: 120  # SIGUSR2 this long before the time limit: time to finish the update and checkpoint
max_num_timeout: 5  # requeues after a time limit (submitit's default 0: none); preemptions do not count
