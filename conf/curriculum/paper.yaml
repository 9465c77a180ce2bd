# Paper section 3.5: opening shrinks from 60 to env.window_size over 800 episodes
enabled: true
start: 60.0
warmup: 800
