"""Demonstrations: load (npz, csv, LASA), time-normalise onto a common phase, toy sets.

Demos are ``(K, T, D)`` at phases ``linspace(0, 1, T)``; flattened ``(K, T*D)`` time-major.
The demonstrations' distribution d(x; Theta_D) of thesis eq. 3.1 is a Gaussian fitted on
`Demonstrations.flat()`.
"""

from torch_demoopt.demos.demonstrations import (
    Demonstrations,
    check_demo,
    default_dof_names,
    resample_to_phase,
)
from torch_demoopt.demos.lasa import DEFAULT_LASA_SHAPE, lasa_shapes, load_lasa
from torch_demoopt.demos.loaders import SUPPORTED_FORMATS, load_csv, load_demos, load_npz
from torch_demoopt.demos.synthetic import half_smooth_half_rough, smooth_1d

__all__ = [
    "DEFAULT_LASA_SHAPE",
    "SUPPORTED_FORMATS",
    "Demonstrations",
    "check_demo",
    "default_dof_names",
    "half_smooth_half_rough",
    "lasa_shapes",
    "load_csv",
    "load_demos",
    "load_lasa",
    "load_npz",
    "resample_to_phase",
    "smooth_1d",
]
