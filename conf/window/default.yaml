# Sliding windows (seed section 3.1.2).
defaults:
  - base_window
  - _self_

size: "11"       # points (11) or a fraction of T ("3/15"); size = T: one window
stride: 1
coupled: true    # shared samples of one global policy (ours) or independent windows (seed)
# coupled only: "average" (eq. 3.25 + PD repair), "global" (optim/consensus.py), or
# "auto": global in joint space, average in task space (measured; config/schema.py
# check_choices says why)
consensus: auto
amax: 0.01          # global: cap on a = B/(B+eta) in windows that see a penalty, in (0, 1]
