# The seed's algorithm as the gaussian policy runs it: a full trajectory Gaussian per
# window, the weighted ML update (seed eqs. 3.21-3.23), the seed's B = 1. Select it with
# `optimizer=gaussian` (add `window.coupled=false` for the seed's independent windows
# and their merges, conf/merge/). Warm starts and the online loop need it.
defaults:
  - default
  - _self_

policy: gaussian
B: 1.0
