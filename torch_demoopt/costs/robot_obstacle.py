"""Whole-arm obstacle reward (seed eq. 3.2 over every collision sphere) and collision check.

The seed evaluates eq. 3.2, R(x) = sum_t max(eps - d(x_t), 0), for the end effector only,
which lets the arm hit an obstacle the hand avoids (Sec. 4.3, Fig. 4.22b). Here every
sphere p of the arm (`RobotSpheres`) contributes, with the distance measured from the
sphere's surface, ``d_p = sdf(c_p(q_t)) - radius_p``:

    r_t = -weight * sum_p max(eps - d_p, 0) / eps,

scaled as in `costs.obstacle.ObstacleReward` (sign flipped into a reward, penetration in
units of eps), so one sphere touching an obstacle costs `weight` per step, as the end
effector alone does in task space. Optionally a self-collision term of the same form uses
the clearance between sphere pairs of non-adjacent links (``|c_i - c_j| - r_i - r_j``).

Joint trajectories (N, T, D) are flattened to (N*T, D) for the FK kernel, which takes one
batch axis; rewards are per time step (N, T) and pointwise in time.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import torch

from torch_demoopt.costs.obstacle import _check_number
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots.spheres import RobotSpheres

__all__ = ["RobotObstacleReward", "robot_clearance", "robot_collision_free"]

SDF = Callable[[torch.Tensor], torch.Tensor]


def robot_clearance(q: torch.Tensor, spheres: RobotSpheres, sdf: SDF) -> torch.Tensor:
    """Signed distance from every sphere surface to the obstacles.

    Args:
        q: (..., D) joint angles [rad].
        spheres: the arm's collision spheres (P of them).
        sdf: signed distance, (..., dim) points [m] -> (...) [m], dim = `spheres.dim`.

    Returns:
        (..., P) ``sdf(c_p) - radius_p`` [m], negative where a sphere penetrates.
    """
    c = spheres.centers(q)  # (..., P, dim)
    d = sdf(c).to(dtype=c.dtype, device=c.device)  # (..., P)
    return d - spheres.radii_like(c)


class RobotObstacleReward:
    """Per-time-step obstacle reward summed over all collision spheres of the arm.

    Args:
        spheres: the arm's collision spheres.
        sdf: signed distance, (..., dim) points [m] -> (...) [m], e.g. a `GridSDF` or
            `Scene.analytic_sdf`, in the robot's base frame.
        safety_radius: eps [m], > 0; sphere-surface distances below it are penalised.
        weight: reward per time step and sphere at zero distance [reward units], >= 0.
        self_collision_weight: weight of the same term on sphere-pair clearances of
            non-adjacent links, >= 0; 0 (default) switches self-collision off.
        self_pairs: (Q, 2) sphere pairs for self-collision; default
            ``spheres.self_collision_pairs()``.
        self_margin: eps of the self-collision term [m], > 0; default `safety_radius`.
    """

    def __init__(
        self,
        spheres: RobotSpheres,
        sdf: SDF,
        safety_radius: float,
        weight: float = 100.0,
        self_collision_weight: float = 0.0,
        self_pairs: torch.Tensor | None = None,
        self_margin: float | None = None,
    ):
        if not isinstance(spheres, RobotSpheres):
            raise UserInputError(
                f"RobotObstacleReward needs RobotSpheres, got {type(spheres).__name__}."
            )
        if not callable(sdf):
            raise UserInputError(f"RobotObstacleReward needs a callable sdf, got {sdf!r}.")
        self.spheres = spheres
        self.sdf = sdf
        self.safety_radius = _check_number(safety_radius, "obstacle safety_radius", True)
        self.weight = _check_number(weight, "obstacle reward weight", False)
        self.self_collision_weight = _check_number(
            self_collision_weight, "self_collision_weight", False
        )
        self.self_margin = (
            self.safety_radius
            if self_margin is None
            else _check_number(self_margin, "self-collision margin", True)
        )
        self.self_pairs = None
        if self.self_collision_weight > 0:
            self.self_pairs = spheres.self_collision_pairs() if self_pairs is None else self_pairs

    def __repr__(self) -> str:
        return (
            f"RobotObstacleReward({len(self.spheres)} spheres, safety_radius="
            f"{self.safety_radius}, weight={self.weight}, "
            f"self_collision_weight={self.self_collision_weight})"
        )

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """Rewards of every time step.

        Args:
            q: (N, T, D) joint trajectories [rad] (any leading batch shape works).

        Returns:
            (N, T) rewards <= 0 in q's dtype and device; 0 where every sphere keeps at
            least `safety_radius` from the obstacles (and from the other links).
        """
        c = self.spheres.centers(q)  # (N, T, P, dim)
        r = self.spheres.radii_like(c)
        eps = self.safety_radius
        d = self.sdf(c).to(dtype=c.dtype, device=c.device) - r  # (N, T, P)
        out = -self.weight * ((eps - d).clamp(min=0) / eps).sum(-1)  # (N, T)
        if self.self_pairs is not None and self.self_pairs.numel():
            pairs = self.self_pairs.to(c.device)
            i, j = pairs[:, 0], pairs[:, 1]
            ds = (c[..., i, :] - c[..., j, :]).norm(dim=-1) - r[i] - r[j]  # (N, T, Q)
            m = self.self_margin
            out = out - self.self_collision_weight * ((m - ds).clamp(min=0) / m).sum(-1)
        return out


def robot_collision_free(
    q: torch.Tensor,
    spheres: RobotSpheres,
    sdf: SDF,
    margin: float = 0.0,
    self_pairs: torch.Tensor | None = None,
) -> torch.Tensor:
    """Whether every sphere of every link keeps more than `margin` at every time step.

    Args:
        q: (N, T, D) joint trajectories [rad].
        spheres: the arm's collision spheres.
        sdf: signed distance, (..., dim) points [m] -> (...) [m].
        margin: required clearance of each sphere surface [m]; 0 means "not touching".
        self_pairs: (Q, 2) sphere pairs that must not overlap either (self-collision);
            None (default) checks obstacles only.

    Returns:
        (N,) bool; ``.double().mean()`` is the whole-arm collision-free rate.
    """
    if q.ndim < 2:
        raise UserInputError(f"q must be (N, T, D) joint trajectories, got shape {tuple(q.shape)}.")
    if (
        isinstance(margin, bool)
        or not isinstance(margin, numbers.Real)
        or not math.isfinite(margin)
    ):
        raise UserInputError(f"collision margin must be a finite number, got {margin!r}.")
    with torch.no_grad():
        ok = (robot_clearance(q, spheres, sdf) > margin).reshape(q.shape[0], -1).all(-1)
        if self_pairs is not None and self_pairs.numel():
            ds = spheres.self_distances(q, self_pairs)  # (N, T, Q)
            ok &= (ds > 0).reshape(q.shape[0], -1).all(-1)
    return ok
