# @package _global_
# Figs. 3.11-3.12: window size on the smooth toy (10 demos y(s), T = 15, demos/toy.py:
# lifted to the (phase, y) plane because scenes are 2-D/3-D), a disc over part of the demos
# in the left part of the movement; windows 15/15 (none), 7/15 and 3/15. One command, three
# jobs:
#   python experiments/optimize.py +experiment=fig_3_11_window
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: dofs.png and samples.png (Fig. 3.11 b-d).
defaults:
  - override /task: letter
  - override /scene: empty
  - _self_

task:
  demos: synthetic:smooth_1d     # K = 10 demos, drawn with task.demo_seed
  points: 15
scene:
  obstacles:
    - {kind: circle, center: [0.2143, 0.65], radius: 0.1}   # [phase, y]: step 3 of 15
  safety_radius: 0.03

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      window.size: 15,7,3
