# Primary config of experiments/online.py: the moving-obstacle demo (issue 7, the seed's
# "dynamic obstacles" future work). Everything of config.yaml, plus `online.*`
# (tasks/online.py: budget per update, the moving obstacle and its path). The static scene
# is setting A (the table); the moving sphere is added by the demo.
defaults:
  - base_online_config
  - optimizer: default
  - window: default
  - merge: default
  - logger: default
  - promp: default
  - robot: none
  - scene: pick_place_d
  - task: pick_place
  - override scene: pick_place_a
  - _self_

space: task
method: reps
seed: 0
dtype: float64
device: cpu

hydra:
  run:
    dir: outputs/online/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  sweep:
    dir: outputs/multirun/online/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    subdir: ${hydra.job.num}_${demoopt_dirname:${hydra.job.override_dirname}}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [logger.progress, logger.figures, logger.tensorboard, hydra.verbose]
