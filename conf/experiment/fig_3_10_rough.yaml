# @package _global_
# Fig. 3.10 (c): as fig_3_10_half_smooth, with the obstacle on the demo mean in the rough
# (second) half instead.
#   python experiments/optimize.py +experiment=fig_3_10_rough
defaults:
  - fig_3_10_half_smooth
  - _self_

scene:
  obstacles:
    - {kind: circle, center: [0.75, 0.64], radius: 0.08}   # [phase, y], step 30 of 41
