"""Baselines the seed compares against: STOMP (sections 3.2.1 and 3.3.1, Figs. 3.9, 3.15),
and Constrained ProMPs (Frank et al., T-RO 2021; `baselines.cpmp`)."""

from torch_demoopt.baselines.cpmp import (
    CPMPConfig,
    CPMPResult,
    collision_probability,
    constrained_promp,
    fit_demos_promp,
)
from torch_demoopt.baselines.stomp import (
    StompConfig,
    StompResult,
    cost_to_go_probabilities,
    finite_difference_matrix,
    noise_covariance,
    precision_matrix,
    sample_noise,
    smoothing_matrix,
    step_costs,
    stomp,
    trajectory_metrics,
)

__all__ = [
    "CPMPConfig",
    "CPMPResult",
    "StompConfig",
    "StompResult",
    "collision_probability",
    "constrained_promp",
    "cost_to_go_probabilities",
    "finite_difference_matrix",
    "fit_demos_promp",
    "noise_covariance",
    "precision_matrix",
    "sample_noise",
    "smoothing_matrix",
    "step_costs",
    "stomp",
    "trajectory_metrics",
]
