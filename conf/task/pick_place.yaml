# Pick-and-place on a table (seed 4.3): 9 wrist trajectories [m], 3 each to boxes 1, 3, 5.
# Selecting this task also selects its scene (setting D) and the seed's 3/15 window; a
# scene=... or window=... on the command line still wins.
defaults:
  - base_task
  - override /scene@_global_.scene: pick_place_d
  - override /window@_global_.window: pick_place
  - _self_

name: pick_place
demos: null          # null: synthetic demos (demos/pick_place.py); or a mocap .csv / .npz [m]
points: 15           # T
start: [0.0, 0.0, 0.10]      # grasp point above the ball (6)
boxes:                       # drop points above boxes 1..5 (box tops at z = 0.08)
  - [-0.24, 0.50, 0.16]
  - [-0.12, 0.50, 0.16]
  - [0.00, 0.50, 0.16]
  - [0.12, 0.50, 0.16]
  - [0.24, 0.50, 0.16]
demo_boxes: [1, 3, 5]
demos_per_box: 3
demo_seed: 0
rate: 120.0          # [Hz]
marker: null         # mocap csv: columns <marker>_x, _y, _z; null: x, y, z
scale: 1.0           # demo file units -> metres
regularization:
  kind: smooth
  strength: 0.1
  lengthscale: 0.1
  jitter: 0.001
