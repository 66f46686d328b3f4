# No obstacles: the optimiser should recover the demonstration distribution.
defaults:
  - base_scene
  - _self_

obstacles: []
safety_radius: 1.0
