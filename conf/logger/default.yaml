defaults:
  - base_logger
  - _self_

tensorboard: true
figures: true
progress: true
