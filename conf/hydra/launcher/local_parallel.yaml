# Sweep jobs in parallel on this machine (Hydra's joblib launcher, loky processes):
#   python experiments/optimize.py -m hydra/launcher=local_parallel window.size=3,5
# One job per process; torch inside each job stays single-threaded (TORCH_DEMOOPT_THREADS),
# so n_jobs is the number of cores the sweep uses. See docs/launchers.md.
defaults:
  - joblib
  - _self_

n_jobs: 2        # concurrent jobs; -1 = one per CPU core
prefer: processes
verbose: 0
