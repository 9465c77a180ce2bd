# Paper section 3.5: the opening shrinks from 60 to env.window_size over 800 episodes. These are
# CurriculumConfig's defaults (uav_snn_rl/training/config.py: enabled, start 60, warmup 800), so nothing is
# repeated here; curriculum=none switches it off.
