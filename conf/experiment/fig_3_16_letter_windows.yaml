# @package _global_
# Figs. 3.16-3.17: the letter heee (T = 41, one circle on the demo mean at t = 15) with
# windows of 41, 21, 11 and 3 points. One command runs the four jobs:
#   python experiments/optimize.py +experiment=fig_3_16_letter_windows
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: samples.png (Fig. 3.16), dofs.png (Fig. 3.17).
defaults:
  - override /task: letter
  - override /scene: letter_default
  - _self_

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      window.size: 41,21,11,3
