# @package _global_
# Figs. 4.10-4.24: pick-and-place settings A-D (conf/scene/pick_place_{a,b,c,d}.yaml), the
# optimised distribution's ProMP conditioned on every box 1-5. One command, four jobs:
#   python experiments/optimize.py +experiment=fig_4_24_pick_place
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: promp_dofs.png (Figs. 4.10/4.13/4.16/4.19), views.png (Fig. 4.24),
# curves.png (Fig. 4.23).
defaults:
  - override /task: pick_place
  - _self_

promp:
  condition_on: [1, 2, 3, 4, 5]

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      scene: pick_place_a,pick_place_b,pick_place_c,pick_place_d
