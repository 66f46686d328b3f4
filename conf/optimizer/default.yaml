# Modified REPS (seed eqs. 3.3-3.23); see torch_demoopt/optim/optimize.py.
defaults:
  - base_optimizer
  - _self_

policy: deformation  # deformation (q = a smooth deformation of d, optim/deformation.py) |
                     # gaussian (a full Gaussian per window, the seed's weighted ML update)
B: 0.05          # weight of KL(p || d) (the seed's and the gaussian policy's runs used 1.0)
epsilon: 2.0     # KL bound per window and iteration [nats]
samples: 200     # rollouts per iteration (deformation: fitted per stratum, see rollouts)
rollouts: 1000   # deformation: rollouts evaluated per iteration; the update fits all those
                 # with a penalty and those without, up to `samples` of each, reweighted
iterations: 100  # iteration cap
zeta: 0.1        # start: diag(Sigma_D) + zeta (relative to the data variance)
tol: 0.001       # converged: reward and KL to the demos settle to this fraction (optimize.py)
patience: 10     # convergence block; the deformation averages its last `patience` iterates
