# How the window distributions become one trajectory distribution.
defaults:
  - base_merge
  - _self_

kind: chain      # chain (ours) | average (eq. 3.25) | blend (seed pseudo code)
samples: 1000    # blend only
mismatch: 3.0    # blend only
