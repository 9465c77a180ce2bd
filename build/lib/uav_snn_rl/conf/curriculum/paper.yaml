# Paper section 3.5: the opening shrinks from 60 to env.window_size over 800 episodes (CurriculumConfig's
# defaults in uav_snn_rl/training/config.py: enabled, start 60, warmup 800)
enabled: true
