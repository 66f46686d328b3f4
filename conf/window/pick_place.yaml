# The seed's window for the 3-D experiments (4.3.3): 3 of 15 points.
defaults:
  - base_window
  - _self_

size: "3/15"
stride: 1
coupled: true
# coupled only: "average" (eq. 3.25 + PD repair), "global" (optim/consensus.py), or
# "auto": global in joint space, average in task space (measured; config/schema.py
# check_choices says why)
consensus: auto
amax: 0.01          # global: cap on a = B/(B+eta) in windows that see a penalty, in (0, 1]
