# The paper's task (spec/environment.md): three planes at x = 60, 70, 80, one 20 x 20 opening centred at (50, 50),
# no walls, no disturbances, the 6-D observation. TaskConfig's defaults (uav_snn_rl/envs/tasks.py) are this task.
name: paper
