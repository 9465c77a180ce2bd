# Rectangles and ellipses of varied aspect, two openings on some planes (docs/task.md).
name: shapes
observe_next: true
train:
  entry_x: [55, 65]
  spacing: [10, 14]
  center_y: [40, 60]
  center_z: [40, 60]
  width: [14, 32]
  height: [14, 32]
  ellipse_prob: 0.5
  second_opening_prob: 0.3
heldout:
  entry_x: [52, 68]
  spacing: [9, 15]
  center_y: [36, 64]
  center_z: [36, 64]
  width: [12, 36]
  height: [12, 36]
  ellipse_prob: 0.5
  second_opening_prob: 0.5
