# One complete episode per update with the current policy (the paper protocol)
kind: episode
num_envs: 1
