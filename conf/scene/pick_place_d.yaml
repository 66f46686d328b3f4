# Pick-and-place, setting D (seed 4.3.2, Fig. 4.9 g/h): a box lying on its side in the table
# centre, turned 30 deg about z (not orthogonal to y). The primitives are axis-aligned, so the
# turned box is four overlapping blocks along its long axis (0.3 m long, 0.1 m thick, 0.3 m
# tall). Every demonstration comes within the safety radius of it where it crosses the
# table centre (at |x| <= 0.15, z = 0.28-0.34; 3 of 9 pass through it), so clearing it takes
# a lift (z) and, near its ends, a sideways push (x).
defaults:
  - pick_place_a
  - _self_

obstacles:
  - {kind: box, center: [0.0, 0.25, -0.02], size: [0.9, 0.8, 0.04]}      # table top
  - {kind: box, center: [-0.104, 0.18, 0.15], size: [0.09, 0.10, 0.30]}  # turned box, block 1
  - {kind: box, center: [-0.035, 0.22, 0.15], size: [0.09, 0.10, 0.30]}  # block 2
  - {kind: box, center: [0.035, 0.26, 0.15], size: [0.09, 0.10, 0.30]}   # block 3
  - {kind: box, center: [0.104, 0.30, 0.15], size: [0.09, 0.10, 0.30]}   # block 4
