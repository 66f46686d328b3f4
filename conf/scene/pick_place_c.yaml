# Pick-and-place, setting C (seed 4.3.2, Fig. 4.9 e/f): a tall obstacle in the front part of the
# table that crosses only the demonstrations to box 5 (they pass y = 0.30-0.38 at x = 0.11-0.19;
# the demos to box 3 stay at x <= 0.03, those to box 1 at x < 0): the three demos to box 5 come
# within the safety radius of it, the others stay > 9 cm away. At 0.5 m it is far taller than
# the demos' lift: going around it in x is the cheap way.
defaults:
  - pick_place_a
  - _self_

obstacles:
  - {kind: box, center: [0.0, 0.25, -0.02], size: [0.9, 0.8, 0.04]}   # table top
  - {kind: box, center: [0.24, 0.34, 0.25], size: [0.16, 0.08, 0.5]}  # box on its end
