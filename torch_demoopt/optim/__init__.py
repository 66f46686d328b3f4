"""The optimiser (seed chapter 3). The default policy solves problem 3.3 in a family of
smooth deformations of d (deformation.py); the full-Gaussian policy is the seed's: modified
REPS (reps.py, eqs. 3.3-3.23), sliding windows (windows.py, section 3.1.2), merges
(merge.py, eq. 3.25 and the pseudo code of 3.1.2), the coupling of windows (coupling.py,
consensus.py), the loop (optimize.py; the bookkeeping both loops share: history.py) and
warm starts (warm_start.py). It knows nothing of scenes, robots or logging: it takes a
reward callable.

The functions share their modules' names, so import them from the modules or the package
top (`from torch_demoopt import optimize`); `torch_demoopt.optim.optimize` is the module.
"""
