# Sliding windows (seed section 3.1.2).
defaults:
  - base_window
  - _self_

size: "11"       # points (11) or a fraction of T ("3/15"); size = T: one window
stride: 1
coupled: true    # shared samples of one global policy (ours) or independent windows (seed)
