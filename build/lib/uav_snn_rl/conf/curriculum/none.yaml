# No curriculum: every episode uses env.window_size
enabled: false
