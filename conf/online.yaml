# Primary config of experiments/online.py: the moving-obstacle demo (issue 7, the seed's
# "dynamic obstacles" future work). Everything of config.yaml, plus `online.*`
# (tasks/online.py: budget per update, the moving obstacle and its path). The static scene
# is setting A (the table); the moving sphere is added by the demo.
# The moving obstacle is `online.obstacle` (default {kind: sphere, radius: 0.05}); to move
# a box instead, replace the radius by a size (Hydra merges into the default dict):
#   python experiments/online.py online.obstacle.kind=box '~online.obstacle.radius' \
#       '+online.obstacle.size=[0.1, 0.1, 0.1]'
defaults:
  - base_online_config
  - optimizer: gaussian  # warm starts need the full-Gaussian policy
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
  callbacks:
    # a sweep job's user error ends that job only; this names the failed jobs at the
    # end and sets the exit code (torch_demoopt/cli.py)
    failed_jobs:
      _target_: torch_demoopt.cli.FailedJobsReport
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [logger.progress, logger.figures, logger.tensorboard, hydra.verbose]
