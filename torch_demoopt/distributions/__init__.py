"""Gaussians over flattened trajectories (gaussian.py: sampling, log-density, KL of seed
eq. 2.3, window marginals, weighted ML of eqs. 3.21-3.22), fitting the demonstration
distribution d with explicit regularisation (fit.py, section 3.1.1; the start of 3.1.3) and
small batched linear algebra (linalg.py). Flattening is time-major: index = t * D + d.
"""
