"""Fitting the demonstration distribution d = N(mu_D, Sigma_D) (seed section 3.1.1).

K demonstrations span at most K-1 directions of the T*D-dimensional trajectory space, so
the sample covariance is singular whenever K <= T*D (always, in practice: 7 LASA demos
against 82 dimensions). The KL terms of the method need Sigma_D^{-1}, so Sigma_D must be
regularised, and *how* decides which deformations the optimiser may use at a bearable
KL price. Two estimators are offered:

- ``ridge``: S + lambda * I_T (x) diag(v). Every direction gets the same extra variance;
  jagged deformations cost as little as smooth ones.
- ``smooth`` (default): shrinkage towards a smooth-in-time prior,
  (1 - alpha) S + alpha * (K_se + j I_T) (x) diag(v), where K_se is a squared-exponential
  kernel over the phase with length scale ``lengthscale`` (fraction of the movement).
  It leaves room for smooth local deformations the demos do not span (what obstacle
  avoidance needs) while keeping jagged ones expensive, so the optimised motions stay
  smooth. The small ``jitter`` j keeps the kernel invertible.

Here v (D,) is the per-DoF variance of the demos averaged over time, so both estimators
are in the data's units; a DoF with no variance at all falls back to a scale taken from
its range (or 1 if it is constant), so zero-variance dimensions do not give a singular d.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.distributions.linalg import symmetrize
from torch_demoopt.errors import UserInputError

KINDS = ("smooth", "ridge")


@dataclass
class Regularization:
    """How the singular sample covariance of few demos is made invertible.

    kind: "smooth" (shrinkage towards a smooth-in-time prior) or "ridge".
    strength: alpha for "smooth" (in [0, 1)), lambda for "ridge" (> 0); relative to v.
    lengthscale: prior length scale as a fraction of the movement ("smooth" only).
    jitter: ridge added to the smooth kernel, relative to v ("smooth" only).
    """

    kind: str = "smooth"
    strength: float = 0.1
    lengthscale: float = 0.1
    jitter: float = 1e-3

    def validate(self) -> None:
        if self.kind not in KINDS:
            raise UserInputError(
                f"regularization.kind={self.kind!r} is unknown; choose one of {list(KINDS)}"
            )
        if self.kind == "smooth" and not (0.0 < self.strength < 1.0):
            raise UserInputError(
                f"regularization.strength={self.strength} must be in (0, 1) for kind=smooth"
            )
        if self.kind == "ridge" and not self.strength > 0.0:
            raise UserInputError(f"regularization.strength={self.strength} must be > 0 for ridge")
        for key in ("lengthscale", "jitter"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise UserInputError(
                    f"task.regularization.{key}={value} must be a finite number > 0"
                )


def dof_scale(trajectories: Tensor) -> Tensor:
    """(K, T, D) -> (D,) per-DoF variance averaged over time, never zero."""
    var = trajectories.var(0).mean(0)  # (D,)
    span = trajectories.amax((0, 1)) - trajectories.amin((0, 1))
    fallback = torch.where(span > 0, (1e-2 * span).square(), torch.ones_like(span))
    return torch.where(var > 1e-12 * fallback.max(), var, fallback)


def smooth_prior(T: int, D: int, scale: Tensor, lengthscale: float, jitter: float) -> Tensor:  # noqa: N803
    """(T*D, T*D) smooth-in-time prior covariance (K_se + jitter I) (x) diag(scale)."""
    z = torch.linspace(0.0, 1.0, T, dtype=scale.dtype, device=scale.device)
    k = torch.exp(-0.5 * (z[:, None] - z[None, :]).square() / lengthscale**2)
    k = k + jitter * torch.eye(T, dtype=scale.dtype, device=scale.device)
    return torch.kron(k, torch.diag(scale))


def fit_trajectory_gaussian(
    trajectories: Tensor, regularization: Regularization | None = None
) -> TrajectoryGaussian:
    """Demonstration distribution from K time-normalised demos.

    Args:
        trajectories: (K, T, D) demonstrations, K >= 2.
        regularization: see the module docstring; default `Regularization()` ("smooth").
    Returns:
        TrajectoryGaussian with mean (T, D) and covariance (T*D, T*D).
    """
    reg = regularization or Regularization()
    reg.validate()
    if not isinstance(trajectories, torch.Tensor):
        hint = (
            " (a Demonstrations object: pass its .positions)"
            if hasattr(trajectories, "positions")
            else " (torch.as_tensor(...) turns an array into one)"
        )
        raise UserInputError(
            f"trajectories must be a (K, T, D) torch.Tensor, got {type(trajectories).__name__}"
            + hint
        )
    if not trajectories.is_floating_point():
        raise UserInputError(
            f"trajectories must be floating point (float64 or float32), got {trajectories.dtype}"
        )
    if trajectories.dim() != 3 or trajectories.shape[0] < 2:
        raise UserInputError(
            f"need demonstrations of shape (K>=2, T, D), got {tuple(trajectories.shape)}"
        )
    if not torch.isfinite(trajectories).all():
        raise UserInputError("demonstrations contain NaN or inf values")
    K, T, D = trajectories.shape  # noqa: N806
    if T <= 3 < D:  # 2-D/3-D positions laid out (K, D, L): the usual slip, not a real T
        warnings.warn(
            f"demonstrations of T={T} steps and D={D} DoF: fewer steps than DoF; if they are "
            f"laid out (K, D, T), transpose them to (K, T, D)",
            stacklevel=2,
        )
    flat = trajectories.reshape(K, T * D)
    mean = flat.mean(0)
    diff = flat - mean
    sample_cov = diff.T @ diff / (K - 1)
    scale = dof_scale(trajectories)
    if reg.kind == "ridge":
        eye_t = torch.eye(T, dtype=flat.dtype, device=flat.device)
        cov = sample_cov + reg.strength * torch.kron(eye_t, torch.diag(scale))
    else:
        prior = smooth_prior(T, D, scale, reg.lengthscale, reg.jitter)
        cov = (1.0 - reg.strength) * sample_cov + reg.strength * prior
    return TrajectoryGaussian(mean.reshape(T, D), symmetrize(cov))


def uncorrelated_start(demo: TrajectoryGaussian, zeta: float) -> TrajectoryGaussian:
    """Initial policy of seed section 3.1.3: demo mean, covariance diag(Sigma_D) + zeta.

    zeta is relative to the per-DoF variance of d averaged over time, so it means the
    same whether the data are in mm or rad.
    """
    if not (math.isfinite(zeta) and zeta >= 0):
        raise UserInputError(f"optimizer.zeta={zeta} must be a finite number >= 0")
    scale = demo.variance.mean(0)  # (D,)
    diag = demo.covariance.diagonal() + zeta * scale.repeat(demo.T)
    return TrajectoryGaussian(demo.mean.clone(), torch.diag(diag))
