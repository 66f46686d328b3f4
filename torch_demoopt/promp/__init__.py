"""Probabilistic Movement Primitives (seed section 2.5.2, eqs. 2.9-2.19).

Basis functions over a phase (``basis``) and the ProMP itself (``promp``): fit from
demonstrations, project a trajectory Gaussian onto the basis, condition on via-points,
sample, save and load, scale in time (``promp``); combine primitives by co-activation,
blending, sequencing and superposing their changes (``operations``). Weights are DoF-major
(``d * J + j``); flattened trajectories are time-major (``t * D + d``).
"""

from torch_demoopt.promp.basis import (
    Basis,
    GaussianBasis,
    SequenceBasis,
    VonMisesBasis,
    basis_from_state_dict,
    linear_phase,
)
from torch_demoopt.promp.operations import (
    blend,
    coactivate,
    on_basis,
    sequence,
    smoothstep,
    superpose,
)
from torch_demoopt.promp.promp import (
    PhaseProfile,
    ProMP,
    condition_weights,
    fit_weights,
    ridge_operator,
)

__all__ = [
    "Basis",
    "PhaseProfile",
    "GaussianBasis",
    "ProMP",
    "SequenceBasis",
    "VonMisesBasis",
    "basis_from_state_dict",
    "blend",
    "coactivate",
    "condition_weights",
    "fit_weights",
    "linear_phase",
    "on_basis",
    "ridge_operator",
    "sequence",
    "smoothstep",
    "superpose",
]
