# No robot: the task is optimised and evaluated in task space only (the default).
defaults:
  - base_robot
  - _self_

name: none
