# Pick-and-place, setting B (seed 4.3.2, Fig. 4.9 c/d): a wall between the ball and the boxes.
# It spans the demonstrations' whole x range (|x| <= 0.36 m; the demos cross y = 0.24 at
# |x| <= 0.15) and stands 0.34 m tall, about the demos' lift there (z = 0.28-0.34): every
# demonstration comes within the safety radius of it, 8 of the 9 (task.demo_seed=0) pass
# through it, and there is free space above.
defaults:
  - pick_place_a
  - _self_

obstacles:
  - {kind: box, center: [0.0, 0.25, -0.02], size: [0.9, 0.8, 0.04]}   # table top
  - {kind: box, center: [0.0, 0.24, 0.17], size: [0.72, 0.08, 0.34]}  # wall
