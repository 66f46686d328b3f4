# The seed's window for the 3-D experiments (4.3.3): 3 of 15 points.
defaults:
  - base_window
  - _self_

size: "3/15"
stride: 1
coupled: true
consensus: average  # coupled only: "average" (eq. 3.25 + PD repair) or "global" (optim/global_step.py)
amax: 0.01          # global: cap on a = B/(B+eta) in windows that see a penalty, in (0, 1]
