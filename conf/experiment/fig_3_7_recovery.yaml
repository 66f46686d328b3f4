# @package _global_
# Figs. 3.7-3.8: recover the demonstration distribution from an uncorrelated start.
# No obstacle and one window over the whole movement (section 3.2.1 comes before the
# windows); LASA heee instead of the thesis' smooth toy (which is fig_3_9_ours without its
# obstacle: `+experiment=fig_3_9_ours scene.obstacles=[]`).
#   python experiments/optimize.py +experiment=fig_3_7_recovery
# Figures: dofs.png (initial, final, demos per DoF), curves.png (KL, reward per iteration).
defaults:
  - override /task: letter
  - override /scene: empty
  - _self_

window:
  size: "1/1"      # S = T, whatever task.points is
