# @package _global_
# Fig. 3.18: the planar 2-link arm redraws the letter heee from the task-space result by
# inverse kinematics (one circle on the demo mean at t = 15). One command:
#   python experiments/optimize.py +experiment=fig_3_18_two_link_ik
# The run folder gets the IK metrics (metrics.json: ik_*, arm_* whole-arm collision of the
# IK'd samples) and arm.gif (the arm following the IK'd mean).
defaults:
  - override /task: letter
  - override /scene: letter_default
  - override /robot: planar_2link
  - _self_

space: task
