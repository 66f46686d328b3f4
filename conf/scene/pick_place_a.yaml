# Pick-and-place, setting A (seed 4.3.2, Fig. 4.9 a/b): no obstacle besides the table.
# Frame: metres, table top at z = 0, ball (6) at the origin, boxes 1..5 in a row along x at
# y = 0.5 (task/pick_place.yaml). The table top is part of the distance field; the demos start
# (z = 0.10) and end (z = 0.16, above the boxes' openings) well above it, farther than the
# safety radius. The ball and the delivery boxes are the task's targets, not obstacles.
defaults:
  - base_scene
  - _self_

obstacles:
  - {kind: box, center: [0.0, 0.25, -0.02], size: [0.9, 0.8, 0.04]}   # table top
# eps_dist [m]: the demonstrations are the path of the wrist marker; the hand and the ball
# it carries reach about 5 cm around it. Measured (benchmarks/pick_place.md): with 3 cm
# setting C keeps 1.2 % of its samples in collision (0.988), with 5 cm 0.5 % (0.995).
safety_radius: 0.05
obstacle_weight: 100.0
source: primitives
grid_lower: [-0.5, -0.2, -0.06]
grid_upper: [0.5, 0.7, 0.6]
grid_resolution: 128       # 7.9 x 7.1 x 5.2 mm voxels
grid_padding: 0.0
