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

`EndEffectorGoalReward` is the task-space goal term of a joint-space reward (seed Sec. 3.1:
R "could also be used to meet ... task specific constraints, which could be extracted out
of the demonstration, such as via points"). At chosen time steps t it penalises the end
effector leaving a Gaussian goal region N(m_t, C_t) (the demos' task-space marginal at t,
or a conditioned goal), as a hinge on the Mahalanobis distance, in the same penalty form
as eq. 3.2:

    r_t = -weight * max(delta_t - threshold, 0),  delta_t = |C_t^(-1/2) (ee(q_t) - m_t)|.

In joint space the KL to the demos does not see the end effector: the cheapest way around
an obstacle near a goal can move the hand off the goal (measured on pick-and-place D: the
flange ended 0.34 m from the demos' end). Unlike the other terms it depends on the absolute
time index, so it needs whole trajectories (coupled windows).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import torch

from torch_demoopt.costs.obstacle import _check_number
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots.spheres import RobotSpheres

__all__ = [
    "EndEffectorGoalReward",
    "RobotObstacleReward",
    "robot_clearance",
    "robot_collision_free",
]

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

        With a gradient asked for (q requires grad) and no self-collision term, the
        configurations are first evaluated without autograd, and the graph is built through
        those with some sphere inside the margin only: elsewhere the hinge and its gradient
        are exactly zero. Few configurations touch the margin (2.8 % of those of a KUKA
        optimisation), so a gradient costs little more than the forward pass
        (docs/design-notes.md, "Where a joint-space run's time goes").
        """
        # with self-collision on, nearly every configuration has some pair within its margin
        # (neighbouring wrist links), and the pass without autograd would only add to it
        if not (q.requires_grad and torch.is_grad_enabled()) or self.self_pairs is not None:
            return self._rewards(q)[0]
        flat = q.reshape(-1, q.shape[-1])  # (B, D), any leading shape
        with torch.no_grad():
            out, active = self._rewards(flat)
        idx = torch.nonzero(active).reshape(-1)
        # a zero of q's graph, so that the reward has a gradient (zero) with nothing active
        out = out + 0.0 * flat[:, 0]
        if idx.numel():
            out = out.index_put((idx,), self._rewards(flat[idx])[0])
        return out.reshape(q.shape[:-1])

    def _rewards(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., D) -> the rewards (...) and where a hinge is active, its input >= 0 (...)."""
        c = self.spheres.centers(q)  # (..., P, dim)
        r = self.spheres.radii_like(c)
        eps = self.safety_radius
        d = self.sdf(c).to(dtype=c.dtype, device=c.device) - r  # (..., P)
        gap = eps - d
        out = -self.weight * (gap.clamp(min=0) / eps).sum(-1)  # (...)
        active = (gap >= 0).any(-1)
        if self.self_pairs is not None and self.self_pairs.numel():
            pairs = self.self_pairs.to(c.device)
            i, j = pairs[:, 0], pairs[:, 1]
            ds = (c[..., i, :] - c[..., j, :]).norm(dim=-1) - r[i] - r[j]  # (..., Q)
            m = self.self_margin
            out = out - self.self_collision_weight * ((m - ds).clamp(min=0) / m).sum(-1)
            active = active | (m - ds >= 0).any(-1)
        return out, active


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


class EndEffectorGoalReward:
    """Hinge on the end effector's Mahalanobis distance to goal regions (module docstring).

    Args:
        ee_fn: (..., D) joint angles [rad] -> (..., dim) end-effector positions [m] in the
            frame of `mean` (e.g. `tasks.robot_setup.end_effector_world` of a robot).
        steps: G time steps (negative counts from the end, -1 = last).
        mean: (G, dim) centres of the goal regions [m].
        cov: (G, dim, dim) their covariances [m^2], positive definite.
        horizon: T, the number of time steps of the trajectories the reward is called on.
        threshold: Mahalanobis radius inside which there is no penalty [std], >= 0.
        weight: penalty per step and std beyond `threshold` [reward units], >= 0.
    """

    def __init__(
        self,
        ee_fn: Callable[[torch.Tensor], torch.Tensor],
        steps,
        mean: torch.Tensor,
        cov: torch.Tensor,
        horizon: int,
        threshold: float = 3.0,
        weight: float = 100.0,
    ):
        if not callable(ee_fn):
            raise UserInputError(f"EndEffectorGoalReward needs a callable ee_fn, got {ee_fn!r}.")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise UserInputError(f"goal reward horizon T={horizon!r} must be an integer >= 1.")
        steps = [int(s) for s in steps]
        bad = [s for s in steps if not -horizon <= s < horizon]
        if bad or not steps:
            raise UserInputError(
                f"goal steps {steps} must be time steps in [-{horizon}, {horizon - 1}] "
                f"(T = {horizon}; -1 is the last), at least one."
            )
        idx = [s % horizon for s in steps]
        if len(set(idx)) != len(idx):
            raise UserInputError(
                f"goal steps {steps} name the same time step twice (T = {horizon})."
            )
        mean = torch.as_tensor(mean)
        cov = torch.as_tensor(cov).to(mean)
        G = len(idx)  # noqa: N806
        if mean.ndim != 2 or mean.shape[0] != G or cov.shape != (G, mean.shape[1], mean.shape[1]):
            raise UserInputError(
                f"goal regions: mean must be ({G}, dim) and cov ({G}, dim, dim) for steps "
                f"{steps}, got {tuple(mean.shape)} and {tuple(cov.shape)}."
            )
        chol, info = torch.linalg.cholesky_ex(0.5 * (cov + cov.transpose(-1, -2)))
        if bool((info != 0).any()) or not bool(torch.isfinite(cov).all()):
            raise UserInputError(
                f"goal region covariance(s) at steps {[steps[i] for i in range(G) if info[i]]} "
                "are not positive definite; regularise the demo distribution "
                "(task.regularization) or give a goal std > 0."
            )
        self.ee_fn = ee_fn
        self.steps = torch.tensor(idx, dtype=torch.long, device=mean.device)
        self.mean = mean
        self.chol = chol  # (G, dim, dim) lower, C = L L^T
        self.horizon = horizon
        self.threshold = _check_number(threshold, "goal threshold", False)
        self.weight = _check_number(weight, "goal reward weight", False)

    def __repr__(self) -> str:
        return (
            f"EndEffectorGoalReward(steps={self.steps.tolist()}, threshold={self.threshold}, "
            f"weight={self.weight})"
        )

    def distance(self, q: torch.Tensor) -> torch.Tensor:
        """Mahalanobis distances of the end effector to the goal regions.

        Args:
            q: (N, T, D) joint trajectories [rad].

        Returns:
            (N, G) delta [std].
        """
        if q.ndim < 2 or q.shape[-2] != self.horizon:
            raise UserInputError(
                f"the end-effector goal term needs whole trajectories of T = {self.horizon} "
                f"steps (it knows the absolute time), got shape {tuple(q.shape)}; use coupled "
                "windows (window.coupled=true) or set robot.goal_weight=0."
            )
        ee = self.ee_fn(q[..., self.steps.to(q.device), :])  # (N, G, dim)
        e = (ee - self.mean.to(ee)).unsqueeze(-1)  # (N, G, dim, 1)
        z = torch.linalg.solve_triangular(self.chol.to(ee), e, upper=False)
        return z.squeeze(-1).norm(dim=-1)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """Rewards of every time step.

        Args:
            q: (N, T, D) joint trajectories [rad], cut at the limits as executed.

        Returns:
            (N, T) rewards <= 0 in q's dtype and device; non-zero only at the goal steps
            where the end effector lies beyond `threshold` std of its goal region.
        """
        pen = self.weight * (self.distance(q) - self.threshold).clamp(min=0)  # (N, G)
        out = q.new_zeros(q.shape[:-1])
        out[..., self.steps.to(q.device)] = -pen
        return out
