"""Gaussian distributions over whole trajectories.

A trajectory of T time steps and D degrees of freedom is flattened **time-major**:
index `t * D + d`, so `x.reshape(N, T * D)` of a `(N, T, D)` tensor is the flat form and
a time window `[t0, t0 + S)` is the contiguous slice `[t0 * D, (t0 + S) * D)`.

`TrajectoryGaussian` carries an optional batch shape in front: the optimiser keeps all
sliding windows as one `TrajectoryGaussian` with batch shape `(W,)`.

Implements: closed-form KL, seed eq. 2.3; the demonstration distribution
d = N(mu_D, Sigma_D) and the policy q = N(mu, Sigma) of seed section 3.1.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.distributions.linalg import cholesky, symmetrize
from torch_demoopt.errors import UserInputError


@dataclass(eq=False)
class TrajectoryGaussian:
    """N(mean, covariance) over flattened trajectories.

    Attributes:
        mean: (..., T, D) mean trajectory.
        covariance: (..., T*D, T*D) covariance, time-major flattening.
    The Cholesky factor is computed once, on first use; a covariance that is not positive
    definite raises `torch.linalg.LinAlgError` then.
    """

    mean: Tensor
    covariance: Tensor

    def __post_init__(self) -> None:
        if self.mean.dim() < 2:
            raise UserInputError(f"mean must be (..., T, D), got shape {tuple(self.mean.shape)}")
        m = self.mean.shape[-2] * self.mean.shape[-1]
        if (self.mean.dtype, self.mean.device) != (self.covariance.dtype, self.covariance.device):
            raise UserInputError(
                f"mean is {self.mean.dtype} on {self.mean.device} but covariance "
                f"{self.covariance.dtype} on {self.covariance.device}; give both the same "
                "dtype and device"
            )
        if self.covariance.shape[-2:] != (m, m):
            raise UserInputError(
                f"covariance must be (..., {m}, {m}) for a mean of shape "
                f"{tuple(self.mean.shape)}, got {tuple(self.covariance.shape)}"
            )
        self._chol: Tensor | None = None

    # ----------------------------------------------------------------- shapes
    @property
    def T(self) -> int:  # noqa: N802 - the letter is the convention
        return self.mean.shape[-2]

    @property
    def D(self) -> int:  # noqa: N802
        return self.mean.shape[-1]

    @property
    def batch_shape(self) -> torch.Size:
        return self.mean.shape[:-2]

    @property
    def flat_mean(self) -> Tensor:
        """(..., T*D) time-major."""
        return self.mean.reshape(*self.batch_shape, self.T * self.D)

    @property
    def scale_tril(self) -> Tensor:
        """(..., M, M) lower Cholesky factor of the covariance (cached)."""
        if self._chol is None:
            self._chol = cholesky(self.covariance, "trajectory covariance")
        return self._chol

    @property
    def variance(self) -> Tensor:
        """(..., T, D) marginal variance per time step and DoF."""
        return self.covariance.diagonal(dim1=-2, dim2=-1).reshape(self.mean.shape)

    @classmethod
    def from_flat(cls, flat_mean: Tensor, covariance: Tensor, D: int) -> TrajectoryGaussian:  # noqa: N803
        """Build from a (..., T*D) mean."""
        return cls(flat_mean.reshape(*flat_mean.shape[:-1], -1, D), covariance)

    def to(self, dtype: torch.dtype | None = None, device=None) -> TrajectoryGaussian:
        return TrajectoryGaussian(
            self.mean.to(dtype=dtype, device=device), self.covariance.to(dtype=dtype, device=device)
        )

    # --------------------------------------------------------------- sampling
    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """n samples: (..., n, T, D)."""
        eps = torch.randn(
            (*self.batch_shape, n, self.T * self.D),
            generator=generator,
            dtype=self.mean.dtype,
            device=self.mean.device,
        )
        flat = self.flat_mean[..., None, :] + eps @ self.scale_tril.mT
        return flat.reshape(*self.batch_shape, n, self.T, self.D)

    def log_prob(self, x: Tensor) -> Tensor:
        """Log-density of trajectories x: (..., N, T, D) -> (..., N)."""
        if tuple(x.shape[-2:]) != (self.T, self.D):
            raise UserInputError(
                f"x must be (..., N, {self.T}, {self.D}) trajectories of this distribution "
                f"(T = {self.T} steps, D = {self.D} DoF), got shape {tuple(x.shape)}"
            )
        m = self.T * self.D
        diff = x.reshape(*x.shape[:-2], m) - self.flat_mean[..., None, :]
        z = torch.linalg.solve_triangular(self.scale_tril, diff.mT, upper=False).mT
        half_logdet = torch.log(self.scale_tril.diagonal(dim1=-2, dim2=-1)).sum(-1)
        return (
            -0.5 * z.square().sum(-1) - (half_logdet + 0.5 * m * math.log(2 * math.pi))[..., None]
        )

    # -------------------------------------------------------------- divergence
    def kl(self, other: TrajectoryGaussian) -> Tensor:
        """KL(self || other) in nats, closed form (seed eq. 2.3); shape = broadcast batch."""
        return kl_divergence(self.flat_mean, self.scale_tril, other.flat_mean, other.scale_tril)

    def entropy(self) -> Tensor:
        m = self.T * self.D
        half_logdet = torch.log(self.scale_tril.diagonal(dim1=-2, dim2=-1)).sum(-1)
        return half_logdet + 0.5 * m * (1.0 + math.log(2 * math.pi))

    # --------------------------------------------------------------- marginals
    def window(self, start: int, length: int) -> TrajectoryGaussian:
        """Marginal over time steps [start, start + length)."""
        if not (0 <= start and length >= 1 and start + length <= self.T):
            raise UserInputError(
                f"window [{start}, {start + length}) does not fit a trajectory of T={self.T}"
            )
        a, b = start * self.D, (start + length) * self.D
        return TrajectoryGaussian(
            self.mean[..., start : start + length, :], self.covariance[..., a:b, a:b]
        )

    def windows(self, starts: Tensor, length: int) -> TrajectoryGaussian:
        """All window marginals at once: batch (W,) in front of this distribution's batch.

        Args:
            starts: (W,) first time step of each window.
            length: S, time steps per window.
        """
        steps = starts[:, None] + torch.arange(length, device=starts.device)  # (W, S)
        idx = (steps[..., None] * self.D + torch.arange(self.D, device=starts.device)).reshape(
            len(starts), -1
        )  # (W, S*D)
        mean = self.mean[..., steps, :]  # (..., W, S, D)
        cov = self.covariance[..., idx[:, :, None], idx[:, None, :]]  # (..., W, S*D, S*D)
        return TrajectoryGaussian(mean, cov)

    # ------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Tensor]:
        return {"mean": self.mean.detach().cpu(), "covariance": self.covariance.detach().cpu()}

    @classmethod
    def from_state_dict(cls, state: dict) -> TrajectoryGaussian:
        return cls(state["mean"], state["covariance"])


def kl_divergence(mu0: Tensor, chol0: Tensor, mu1: Tensor, chol1: Tensor) -> Tensor:
    """KL(N(mu0, L0 L0^T) || N(mu1, L1 L1^T)), seed eq. 2.3.

    Args:
        mu0, mu1: (..., M) means; chol0, chol1: (..., M, M) lower Cholesky factors.
    Returns:
        (...) nats.
    """
    m = mu0.shape[-1]
    chol1 = chol1.expand(*_broadcast_shape(chol0.shape, chol1.shape))
    chol0 = chol0.expand_as(chol1)
    a = torch.linalg.solve_triangular(chol1, chol0, upper=False)  # L1^-1 L0
    trace = a.square().sum((-2, -1))
    diff = (mu1 - mu0)[..., None]
    diff = diff.expand(*chol1.shape[:-2], m, 1)
    maha = torch.linalg.solve_triangular(chol1, diff, upper=False).square().sum((-2, -1))
    logdet = 2.0 * (
        torch.log(chol1.diagonal(dim1=-2, dim2=-1)).sum(-1)
        - torch.log(chol0.diagonal(dim1=-2, dim2=-1)).sum(-1)
    )
    return 0.5 * (trace + maha - m + logdet)


def _broadcast_shape(a: tuple[int, ...], b: tuple[int, ...]) -> tuple[int, ...]:
    """The broadcast of two shapes. `torch.broadcast_shapes` would do, but its first call
    imports sympy (0.3 s, paid by every process's first KL) and each call costs ~12 us."""
    n = max(len(a), len(b))
    a, b = (1,) * (n - len(a)) + tuple(a), (1,) * (n - len(b)) + tuple(b)
    if any(x != y and 1 not in (x, y) for x, y in zip(a, b, strict=True)):
        raise ValueError(f"shapes {a} and {b} do not broadcast")
    return tuple(y if x == 1 else x for x, y in zip(a, b, strict=True))


def weighted_moments(x: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
    """Weighted ML mean and unbiased covariance, seed eqs. 3.21-3.22.

    Args:
        x: (..., N, M) samples; weights: (..., N) non-negative, any scale.
    Returns:
        mean (..., M), covariance (..., M, M).
    The seed's normaliser z has a typo (its numerator is identically zero). For
    self-normalised weights w~ = w / sum(w) the unbiased ("reliability weights")
    normaliser is z = 1 - sum(w~^2), i.e. ((sum w)^2 - sum w^2) / sum w for raw weights:
    with equal weights it gives the familiar 1/(N-1).
    """
    w = weights / weights.sum(-1, keepdim=True)
    mean = (w[..., None] * x).sum(-2)
    diff = x - mean[..., None, :]
    z = (1.0 - w.square().sum(-1)).clamp_min(torch.finfo(x.dtype).eps)
    cov = (diff * w[..., None]).mT @ diff / z[..., None, None]
    return mean, symmetrize(cov)
