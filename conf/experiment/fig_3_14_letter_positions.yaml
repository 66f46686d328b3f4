# @package _global_
# Figs. 3.14-3.15: the letter heee (T = 41, default window 11) with a circle of radius 3 mm
# on the demo mean at t = 8, 15 or 28. One command, three jobs:
#   python experiments/optimize.py +experiment=fig_3_14_letter_positions
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: curves.png (Fig. 3.14), samples.png (Fig. 3.15).
defaults:
  - override /task: letter
  - override /scene: letter_default
  - _self_

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      scene.obstacles: >-
        [{kind: circle, center: [-8.4, 23.1], radius: 3}],
        [{kind: circle, center: [-15.7, 13.9], radius: 3}],
        [{kind: circle, center: [-10.2, -20.6], radius: 3}]
