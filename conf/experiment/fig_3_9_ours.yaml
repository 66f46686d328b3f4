# @package _global_
# Fig. 3.9 (b): our method on the smooth toy demonstrations (10 curves y(s) over the phase
# s, demos/toy.py: lifted to the (phase, y) plane because scenes are 2-D/3-D) with one disc
# obstacle across them, one window over the whole movement (section 3.2.1), 10 seeds.
# Fig. 3.9 (a), STOMP with uncorrelated noise on the same problem: fig_3_9_stomp.
#   python experiments/optimize.py +experiment=fig_3_9_ours
#   python experiments/summarize.py outputs/multirun/<date>/<time>
defaults:
  - override /task: letter
  - override /scene: empty
  - _self_

task:
  demos: synthetic:smooth_1d     # K = 10 demos, drawn with task.demo_seed
  points: 41
scene:
  obstacles:
    - {kind: circle, center: [0.5, 0.95], radius: 0.1}   # [phase, y]: on the demo mean
  safety_radius: 0.03
window:
  size: "1/1"

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      seed: range(10)
