# @package _global_
# Fig. 3.9 (a): STOMP with uncorrelated exploration noise (and, as STOMP does then, no
# smoothing projection of its update) on the problem of fig_3_9_ours, 10 seeds; its
# collision_free_rate is 0/1 per run, so the summary's mean over seeds is the rate of
# collision-free runs. Needs the `method` key of experiments/optimize.py.
#   python experiments/optimize.py +experiment=fig_3_9_stomp
#   python experiments/summarize.py outputs/multirun/<date>/<time>
# Figures per job: trajectory.png (demos, obstacle, STOMP's result), curves.png.
defaults:
  - fig_3_9_ours
  - _self_

method: stomp
stomp:
  noise: uncorrelated
