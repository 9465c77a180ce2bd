# Everything at once: offsets, shapes, two openings, walls, wind, noise and delay (docs/task.md).
name: full
observe_next: true
train:
  entry_x: [55, 65]
  spacing: [10, 14]
  center_y: [40, 60]
  center_z: [40, 60]
  width: [14, 30]
  height: [14, 30]
  ellipse_prob: 0.3
  second_opening_prob: 0.2
  wall_prob: 0.3
  wind: 0.1
  gust_sigma: 0.05
  obs_noise_pos: 0.5
  obs_noise_vel: 0.05
  action_noise: 0.05
  delay: [0, 1]
heldout:
  entry_x: [52, 68]
  spacing: [9, 15]
  center_y: [36, 64]
  center_z: [36, 64]
  width: [12, 32]
  height: [12, 32]
  ellipse_prob: 0.5
  second_opening_prob: 0.3
  wall_prob: 0.5
  wind: 0.2
  gust_sigma: 0.1
  obs_noise_pos: 1.0
  obs_noise_vel: 0.1
  action_noise: 0.1
  delay: [0, 2]
