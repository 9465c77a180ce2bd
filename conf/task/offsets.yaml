# Per-plane centre offsets and sizes (docs/task.md). The held-out ranges are wider than the training ones.
name: offsets
observe_next: true       # the next plane's opening is in the observation: offsets differ from plane to plane
max_openings: 1          # one opening per plane on this level
train:
  entry_x: [55, 65]
  spacing: [10, 14]
  center_y: [40, 60]
  center_z: [40, 60]
  width: [14, 26]
  height: [14, 26]
heldout:
  entry_x: [52, 68]
  spacing: [9, 15]
  center_y: [36, 64]
  center_z: [36, 64]
  width: [12, 28]
  height: [12, 28]
