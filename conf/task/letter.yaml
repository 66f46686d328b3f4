# Redrawing a handwritten letter (seed section 3.3): LASA demonstrations in task space.
# Selecting this task also selects its scene (letter_default) and window (default, 11
# points); a scene=... or window=... on the command line still wins.
defaults:
  - base_task
  - override /scene@_global_.scene: letter_default
  - override /window@_global_.window: default
  - _self_

name: letter
shape: heee      # any LASA shape; ignored when `demos` is set
demos: null      # path to .npz / .csv / csv directory, or lasa:<shape>; overrides `shape`
points: 41       # T
regularization:
  kind: smooth   # smooth | ridge (see torch_demoopt/distributions/fit.py)
  strength: 0.1
  lengthscale: 0.1
  jitter: 0.001
