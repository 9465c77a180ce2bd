# The task's numbers (spec/environment.md) are the schema's defaults: TaskParams in uav_snn_rl/envs/dynamics.py,
# one line of documentation per field (plus env.window_size and env.device, uav_snn_rl/envs/config.py).
