# The task's numbers (spec/environment.md); every value is documented in uav_snn_rl/training/config.py
window_size: 20.0
dt: 0.5
v_max: 3.0
max_steps: 220
