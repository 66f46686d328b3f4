"""Probabilistic Movement Primitives (seed section 2.5.2, eqs. 2.9-2.19).

Basis functions over a phase (``basis``) and the ProMP itself (``promp``): fit from
demonstrations, project a trajectory Gaussian onto the basis, condition on via-points,
sample, save and load. Weights are DoF-major (``d * J + j``); flattened trajectories are
time-major (``t * D + d``).
"""

from torch_demoopt.promp.basis import (
    Basis,
    GaussianBasis,
    VonMisesBasis,
    basis_from_state_dict,
    linear_phase,
)
from torch_demoopt.promp.promp import ProMP, fit_weights, ridge_operator

__all__ = [
    "Basis",
    "GaussianBasis",
    "ProMP",
    "VonMisesBasis",
    "basis_from_state_dict",
    "fit_weights",
    "linear_phase",
    "ridge_operator",
]
