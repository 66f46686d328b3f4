# The seed's window for the 3-D experiments (4.3.3): 3 of 15 points.
defaults:
  - base_window
  - _self_

size: "3/15"
stride: 1
coupled: true
