# One complete episode per update with the current policy, one env (the paper protocol): CollectorConfig's
# defaults (uav_snn_rl/training/config.py, kind: episode, num_envs: 1); collector=vector is the batched one.
