# Corridor walls between consecutive planes, each side on or off per corridor ("closed on one side"); docs/task.md.
name: corridor
observe_next: true
max_openings: 1          # one opening per plane on this level
train:
  spacing: [10, 14]
  center_y: [42, 58]
  center_z: [42, 58]
  width: [16, 24]
  height: [16, 24]
  wall_prob: 0.5
heldout:
  spacing: [9, 15]
  center_y: [38, 62]
  center_z: [38, 62]
  width: [14, 26]
  height: [14, 26]
  wall_prob: 0.75
