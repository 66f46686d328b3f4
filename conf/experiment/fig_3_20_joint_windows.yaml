# @package _global_
# Figs. 3.20-3.23: heee drawn by the planar 2-link arm, optimised directly in joint space
# (both links' collision spheres in the reward), with windows of 41, 21, 11 and 3 points.
# One command runs the four jobs:
#   python experiments/optimize.py +experiment=fig_3_20_joint_windows
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: ee_paths.png, dofs.png (joint angles), arm.gif.
defaults:
  - override /task: letter
  - override /scene: letter_default
  - override /robot: planar_2link
  - _self_

space: joint

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      window.size: 41,21,11,3
