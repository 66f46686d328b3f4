"""Obstacle reward (seed eq. 3.2) and a collision check.

The seed's obstacle term is R(x) = sum_t max(eps - d(x_t), 0), with eps the safety radius
around the obstacles and d the distance to the closest obstacle read from a precomputed
distance field. Here it is written as a per-time-step *reward* (higher is better):

    r_t = -weight * max(eps - d(x_t), 0) / eps.

Two choices differ from the printed formula, both documented here once:
- the sign is flipped, so the optimiser maximises rewards;
- the penetration into the safety margin is measured in units of eps, so `weight` is scale
  free: a point touching an obstacle surface (d = 0) costs exactly `weight` per step, whatever
  the workspace units are, so the default weight does not depend on them.

The reward is returned per time step, (N, T); the optimiser sums it over each window (and so
over the whole trajectory when there is a single window, giving eq. 3.2 up to the scaling).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import torch

from torch_demoopt.errors import UserInputError

__all__ = ["ObstacleReward", "collision_free"]

SDF = Callable[[torch.Tensor], torch.Tensor]


def _check_number(value, what: str, positive: bool) -> float:
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    ok = (
        not isinstance(value, bool)
        and isinstance(value, numbers.Real)
        and math.isfinite(value)
        and (value > 0 if positive else value >= 0)
    )
    if not ok:
        bound = "> 0" if positive else ">= 0"
        raise UserInputError(f"{what} must be a finite number {bound}, got {value!r}.")
    return float(value)


class ObstacleReward:
    """Per-time-step obstacle reward, seed eq. 3.2 as a scale-free reward.

    Args:
        sdf: signed distance, (..., dim) points [world units] -> (...) [world units], e.g. a
            `GridSDF` or `Scene.analytic_sdf`.
        safety_radius: eps [world units], > 0; distances below it are penalised.
        weight: reward per time step at zero distance [reward units], >= 0.
    """

    def __init__(self, sdf: SDF, safety_radius: float, weight: float = 100.0):
        if not callable(sdf):
            raise UserInputError(f"ObstacleReward needs a callable sdf, got {sdf!r}.")
        self.sdf = sdf
        self.safety_radius = _check_number(safety_radius, "obstacle safety_radius", True)
        self.weight = _check_number(weight, "obstacle reward weight", False)

    def __repr__(self) -> str:
        return (
            f"ObstacleReward(sdf={self.sdf!r}, safety_radius={self.safety_radius}, "
            f"weight={self.weight})"
        )

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Rewards of every time step.

        Args:
            x: (N, T, dim) positions [world units] (any leading batch shape works).

        Returns:
            (N, T) rewards <= 0, in x's dtype and device; 0 where d >= safety_radius.
        """
        d = self.sdf(x).to(dtype=x.dtype, device=x.device)  # (N, T)
        eps = self.safety_radius
        return (d - eps).clamp(max=0.0) * (self.weight / eps)


def collision_free(x: torch.Tensor, sdf: SDF, margin: float = 0.0) -> torch.Tensor:
    """Whether every point of each trajectory keeps more than `margin` from the obstacles.

    Args:
        x: (N, T, dim) positions [world units].
        sdf: signed distance, (..., dim) points [world units] -> (...) [world units].
        margin: required clearance [world units]; 0 means "not touching", a positive value
            asks for that much clearance, a negative one tolerates that much penetration.

    Returns:
        (N,) bool, True where d(x[n, t]) > margin for all t.
    """
    if x.ndim < 3:
        raise UserInputError(
            f"x must be (N, T, dim) trajectories, got shape {tuple(x.shape)}; for one "
            "trajectory pass x[None] (a (T, dim) path would be read as T one-point paths)."
        )
    if (
        isinstance(margin, bool)
        or not isinstance(margin, numbers.Real)
        or not math.isfinite(margin)
    ):
        raise UserInputError(f"collision margin must be a finite number, got {margin!r}.")
    with torch.no_grad():
        d = sdf(x)  # (N, T)
    return (d > margin).reshape(x.shape[0], -1).all(dim=-1)
