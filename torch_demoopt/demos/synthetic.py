"""Seeded toy demonstration sets for tests and the thesis' basic experiments (Sec. 3.2).

`smooth_1d` gives smooth, strongly time-correlated 1-D demonstrations like those of the
thesis' Figs. 3.7-3.9; `half_smooth_half_rough` gives demonstrations that are smooth in the
first half and uncorrelated noise in the second (Fig. 3.10), so that the Gaussian of the
demonstrations (d(x; Theta_D), eq. 3.1) is correlated over time only in part of the trajectory.

Both draw every random number from the `torch.Generator` they are given, in float64 and on
the generator's device, then cast to `dtype`: a seed gives the same curves in any dtype.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_demoopt.demos.demonstrations import Demonstrations, _check_points
from torch_demoopt.errors import UserInputError

__all__ = ["half_smooth_half_rough", "smooth_1d"]

_N_FREQ = 3  # sine harmonics per curve: low enough to stay visibly smooth at any T


def _check(K: int, D: int, generator: torch.Generator) -> None:
    if isinstance(K, bool) or not isinstance(K, int) or K < 2:
        raise UserInputError(f"K (number of demos) must be an integer >= 2, got {K!r}.")
    if isinstance(D, bool) or not isinstance(D, int) or D < 1:
        raise UserInputError(f"D (degrees of freedom) must be an integer >= 1, got {D!r}.")
    if not isinstance(generator, torch.Generator):
        raise UserInputError(
            f"generator must be a torch.Generator (e.g. torch.Generator().manual_seed(0)), got "
            f"{type(generator).__name__}."
        )


def _mean_curve(s: Tensor) -> Tensor:
    """(T,) mean of the toy family at phases s: one bump, 0 at both ends, 1 at s = 0.5."""
    return torch.sin(math.pi * s)


def _smooth(K: int, T: int, D: int, amplitude: float, g: torch.Generator) -> Tensor:
    """(K, T, D) float64: mean curve + sum_j a_kjd / j * sin(j pi s + phi_kjd)."""
    s = torch.linspace(0.0, 1.0, T, dtype=torch.float64, device=g.device)
    a = amplitude * torch.randn(K, _N_FREQ, D, generator=g, dtype=torch.float64, device=g.device)
    phi = 2 * math.pi * torch.rand(K, _N_FREQ, D, generator=g, dtype=torch.float64, device=g.device)
    j = torch.arange(1, _N_FREQ + 1, dtype=torch.float64, device=g.device)
    arg = math.pi * j[None, None, :, None] * s[None, :, None, None] + phi[:, None]  # (K,T,J,D)
    dev = ((a / j[:, None])[:, None] * torch.sin(arg)).sum(dim=2)  # (K, T, D)
    return _mean_curve(s)[None, :, None] + dev


def smooth_1d(
    K: int,
    points: int,
    generator: torch.Generator,
    *,
    amplitude: float = 0.2,
    dtype: torch.dtype = torch.float64,
) -> Demonstrations:
    """K smooth 1-D demonstrations around the bump ``sin(pi s)``, s in [0, 1].

    Demo k is ``sin(pi s) + sum_{j=1..3} a_kj / j * sin(j pi s + phi_kj)`` with
    ``a_kj ~ N(0, amplitude^2)`` and ``phi_kj ~ U(0, 2 pi)``.

    Args:
        K: number of demonstrations (>= 2).
        points: T, time steps (>= 2).
        generator: source of all randomness.
        amplitude: scale [a.u.] of the random deviations from the mean curve.
        dtype: floating dtype of the positions.

    Returns:
        `Demonstrations` with positions ``(K, T, 1)`` [a.u.].
    """
    T = _check_points(points)
    _check(K, 1, generator)
    x = _smooth(K, T, 1, amplitude, generator)
    return Demonstrations(
        positions=x.to(dtype),
        names=[f"demo_{k}" for k in range(K)],
        units="a.u.",
        source="synthetic:smooth_1d",
    )


def half_smooth_half_rough(
    K: int,
    points: int,
    generator: torch.Generator,
    D: int = 1,
    *,
    amplitude: float = 0.2,
    rough_std: float | None = None,
    dtype: torch.dtype = torch.float64,
) -> Demonstrations:
    """Demonstrations smooth over the first half and white noise over the second (Fig. 3.10).

    Steps ``t < T // 2`` follow the smooth family of `smooth_1d` (independently per DoF);
    steps ``t >= T // 2`` are the mean curve ``sin(pi s)`` plus noise drawn independently for
    every demo, step and DoF, so they are uncorrelated in time and across demos.

    Args:
        K: number of demonstrations (>= 2).
        points: T, time steps (>= 2).
        generator: source of all randomness.
        D: degrees of freedom (>= 1).
        amplitude: scale [a.u.] of the smooth deviations.
        rough_std: standard deviation [a.u.] of the noise; None uses `amplitude`.
        dtype: floating dtype of the positions.

    Returns:
        `Demonstrations` with positions ``(K, T, D)`` [a.u.].
    """
    T = _check_points(points)
    _check(K, D, generator)
    std = amplitude if rough_std is None else rough_std
    g = generator
    x = _smooth(K, T, D, amplitude, g)
    h = T // 2
    s = torch.linspace(0.0, 1.0, T, dtype=torch.float64, device=g.device)
    noise = std * torch.randn(K, T - h, D, generator=g, dtype=torch.float64, device=g.device)
    x[:, h:] = _mean_curve(s[h:])[None, :, None] + noise
    return Demonstrations(
        positions=x.to(dtype),
        names=[f"demo_{k}" for k in range(K)],
        units="a.u.",
        source="synthetic:half_smooth_half_rough",
    )
