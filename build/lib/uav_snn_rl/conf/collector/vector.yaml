# Many environments in one batched env, TorchRL Collector
kind: vector
num_envs: 256
frames_per_batch: 16384
