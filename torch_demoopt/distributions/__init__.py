"""Gaussians over flattened trajectories (gaussian.py: sampling, log-density, KL of seed
eq. 2.3, window marginals, weighted ML of eqs. 3.21-3.22), fitting the demonstration
distribution d with explicit regularisation (fit.py, section 3.1.1; the start of 3.1.3) and
small batched linear algebra (linalg.py). Flattening is time-major: index = t * D + d.
"""

from torch_demoopt.distributions.fit import (
    Regularization,
    fit_trajectory_gaussian,
    uncorrelated_start,
)
from torch_demoopt.distributions.gaussian import (
    TrajectoryGaussian,
    kl_divergence,
    weighted_moments,
)

__all__ = [
    "Regularization",
    "TrajectoryGaussian",
    "fit_trajectory_gaussian",
    "kl_divergence",
    "uncorrelated_start",
    "weighted_moments",
]
