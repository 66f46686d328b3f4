# @package _global_
# Fig. 3.10 (a, b): demonstrations smooth over the first half and white noise over the
# second (demos/synthetic.py half_smooth_half_rough, 10 demos, T = 41, lifted to the
# (phase, y) plane, demos/toy.py), an obstacle on the demo mean in the smooth half, one
# window over the whole movement (section 3.2.1). The obstacle in the rough half:
# fig_3_10_rough.
#   python experiments/optimize.py +experiment=fig_3_10_half_smooth
# Figures: demos.png (Fig. 3.10 a), samples.png and dofs.png (Fig. 3.10 b).
defaults:
  - override /task: letter
  - override /scene: empty
  - _self_

task:
  demos: synthetic:half_smooth_half_rough   # steps t < T // 2 smooth, the rest rough
  points: 41
scene:
  obstacles:
    - {kind: circle, center: [0.25, 0.66], radius: 0.08}   # [phase, y], step 10 of 41
  safety_radius: 0.03
window:
  size: "1/1"
