# Primary config of experiments/optimize.py. The schema (names, types) is
# torch_demoopt/config/schema.py; `base_config` checks this file and every override
# against it, so a misspelt key fails before anything runs.
#
# Default job: pick-and-place (seed 4.3), setting D, ProMP conditioned on box 4.
# The letter task: `task=letter` (it selects scene=letter_default and window=default).
# A robot: `robot=planar_2link` (letters) | kuka_iiwa14 | urdf (pick_place), optimised in
# task space and mapped to joints by IK (space=task) or in joint space (space=joint).
# `window` and `scene` come before `task` so that a task can select its own defaults.
defaults:
  - base_config
  - optimizer: default
  - window: default
  - merge: default
  - logger: default
  - promp: default
  - robot: none
  - scene: pick_place_d
  - task: pick_place
  - _self_

space: task      # task | joint (joint needs a robot)
method: reps     # reps (this method) | stomp (the baseline; its parameters: stomp.*)
seed: 0
dtype: float64   # float64 | float32
device: cpu      # cpu | cuda | auto

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    # one folder (= one TensorBoard run) per job, named by what the job overrides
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
        # switches that do not change the result stay out of the job folder names
        exclude_keys: [logger.progress, logger.figures, logger.tensorboard, hydra.verbose, experiment]
