# Many environments in one batched env, TorchRL Collector (the fast preset's collector)
kind: vector
num_envs: 256            # enough parallel episodes to fill big minibatches with diverse starts
frames_per_batch: 16384  # 64 steps per env per update: longer than an episode (~40 steps)
