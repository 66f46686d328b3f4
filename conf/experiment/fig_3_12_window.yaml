# @package _global_
# Fig. 3.12: the example of Fig. 3.9 (fig_3_9_ours: the smooth toy, T = 41, a disc on the
# demo mean) without a window (41 points) and with windows of 21 and 11 points. One
# command, three jobs:
#   python experiments/optimize.py +experiment=fig_3_12_window
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: dofs.png, samples.png.
defaults:
  - override /task: letter
  - override /scene: empty
  - _self_

task:
  demos: synthetic:smooth_1d     # K = 10 demos, drawn with task.demo_seed
  points: 41
scene:
  obstacles:
    - {kind: circle, center: [0.5, 0.95], radius: 0.1}   # [phase, y], as fig_3_9_ours
  safety_radius: 0.03

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      window.size: 41,21,11
