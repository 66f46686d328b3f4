# The seed's window for the 3-D experiments (4.3.3): 3 of 15 points.
defaults:
  - base_window
  - _self_

size: "3/15"
stride: 1
coupled: true
# coupled only: "average" (eq. 3.25 + PD repair), "global" (optim/global_step.py), or
# "auto": global in joint space, average in task space (config/schema.py check_choices).
# Pick-and-place uses global in task space too (benchmarks/consensus.md, seed 0): B-D
# collision-free 1.000 against 0.995-1.000 with average, KL to the demos 47-230 against
# 2000-3040, jerk ratio 1.5-3.0 against 40-60, every ProMP conditioned on a box >= 0.97.
consensus: global
amax: 0.01          # global: cap on a = B/(B+eta) in windows that see a penalty, in (0, 1]
