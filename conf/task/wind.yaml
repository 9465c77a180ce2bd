# The paper's layout with wind (constant + Ornstein-Uhlenbeck gusts), sensor and action noise, actuation delay.
name: wind
max_openings: 1          # one opening per plane on this level
train:
  wind: 0.1
  gust_sigma: 0.05
  obs_noise_pos: 0.5
  obs_noise_vel: 0.05
  action_noise: 0.05
  delay: [0, 1]
heldout:
  wind: 0.2
  gust_sigma: 0.1
  obs_noise_pos: 1.0
  obs_noise_vel: 0.1
  action_noise: 0.1
  delay: [0, 2]
