"""Probabilistic Movement Primitives (seed section 2.5.2, eqs. 2.9-2.19).

Model. A trajectory of ``D`` DoFs over phases ``z_1..z_T`` is ``y_t = Psi_t w + eps_y``
(eq. 2.9, 2.13) with ``eps_y ~ N(0, Sigma_y)``, ``Sigma_y = diag(sigma_y)`` and weights
``w ~ N(mu_w, Sigma_w)``. Marginalising ``w`` gives the Gaussian trajectory distribution
``N(Psi mu_w, Psi Sigma_w Psi^T + Sigma_y)`` (eqs. 2.14-2.15).

Layouts (fixed for the whole package):

* Weights are DoF-major: ``w = [w_dof0 (J), w_dof1 (J), ...]``, index ``d * J + j``;
  ``M = D * J``.
* Flattened trajectories are time-major: index ``t * D + d`` (positions only). With
  velocities the state per step is ``[q_t (D), qdot_t (D)]`` (eq. 2.9), index
  ``t * 2D + k``.
* ``Psi`` is block diagonal per time step: ``Psi[t*D + d, d*J + j] = phi_j(z_t)``; the
  velocity rows use ``phi'_j(z_t) * dz/dt`` (eq. 2.11).

Time. A ProMP runs its phase from 0 to 1 in ``duration`` seconds (default 1 s), so at the
nominal speed ``dz/dt = 1 / duration``; velocities in [unit/s] use that phase speed
(``phase_speed``), and ``time_scaled(k)`` is the same path in k times the duration (the
weights are unchanged, velocities divided by k). ``phase_profile`` integrates a
time-varying speed into phases and phase speeds for any of the methods that take them.

Noise terms ``sigma_y`` and ``sigma_obs`` are **variances** (the diagonal of Sigma_y and
Sigma_y^*), in [unit^2]. Velocity rows carry no ``sigma_y``: it models i.i.d. position
noise, whose time derivative is not defined.

Learning (eq. 2.10 and ML). Per-trajectory weights come from ridge regression
``w = (Phi^T Phi + lambda I)^-1 Phi^T y`` per DoF. ``lambda`` is *relative*:
``lambda = ridge * mean(diag(Phi^T Phi))``, so the same ``ridge`` behaves alike for any T
and J. ``mu_w`` and ``Sigma_w`` are the ML (1/K) mean and covariance of the weights. With
fewer demonstrations than weights, that covariance is singular; we add
``sigma_w_reg * mean(diag(Sigma_w)) * I`` (falling back to ``mean(mu_w^2)`` and then 1 when
the spread is zero). ``sigma_y`` defaults to the ML residual variance per DoF, floored at
``sigma_y_floor`` times the DoF's data variance.

Projection of a trajectory Gaussian (``from_gaussian``). With the per-DoF least-squares
operator ``A = (Phi^T Phi + lambda I)^-1 Phi^T`` (``lambda`` as above), applied blockwise to
the time-major trajectory, ``mu_w = A mu`` and ``Sigma_w = A Sigma A^T``. This is the
population version of fitting weights to samples of ``N(mu, Sigma)``, so ``from_gaussian``
and ``from_samples`` agree as the number of samples grows. Its default ``sigma_y`` is the
expected squared residual ``mean_t [((I-P) mu)_t^2 + ((I-P) Sigma_dd (I-P)^T)_tt]`` with
``P = Phi A``, again the population version of the sample ML estimate.

Conditioning (eqs. 2.16-2.19). Observations ``y* ~ N(H w, R)`` with ``H`` the selected rows
of ``Psi`` (several phases and/or a subset of DoFs stacked) give
``L = Sigma_w H^T (R + H Sigma_w H^T)^-1``, ``mu_new = mu_w + L (y* - H mu_w)`` and
``Sigma_new = Sigma_w - L H Sigma_w``. ``condition_state`` stacks position and velocity
rows of several via points into one ``H`` (velocity rows ``phi'(z) dz/dt``); every
conditioning goes through the same update (`condition_weights`). We solve with a Cholesky
factor (no explicit inverse) and evaluate ``Sigma_new`` in the equivalent Joseph form
``(I - L H) Sigma_w (I - L H)^T + L R L^T``, which stays positive semi-definite under
round-off, then symmetrise. As in eq. 2.16 the observation carries ``sigma_obs`` only; add
``sigma_y`` to it to observe a noisy sample instead of the underlying ``Psi w``.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError
from torch_demoopt.promp.basis import (
    Basis,
    VonMisesBasis,
    _check_phase,
    basis_from_state_dict,
    linear_phase,
)

__all__ = ["PhaseProfile", "ProMP", "condition_weights", "fit_weights", "ridge_operator"]


class PhaseProfile(NamedTuple):
    """An execution's timing (`ProMP.phase_profile`): t [s], z [-], dz_dt [1/s], each (T,)."""

    t: Tensor
    z: Tensor
    dz_dt: Tensor


_FORMAT = "torch_demoopt.promp.ProMP"
_MAX_PROFILE_STEPS = 1_000_000  # a phase profile longer than this is a unit mistake
_VERSION = 1


# --------------------------------------------------------------------------- helpers


def _to_float_tensor(x: Any, name: str, where: str, like: Tensor | None = None) -> Tensor:
    """Tensor of ``like``'s dtype/device (or ``x``'s own floating dtype)."""
    if isinstance(x, Tensor):
        t = x
    else:
        # build directly in the target dtype: a Python float must not pass through float32
        kw = {} if like is None else {"dtype": like.dtype, "device": like.device}
        try:
            t = torch.as_tensor(x, **kw)
        except (TypeError, ValueError, RuntimeError):
            raise UserInputError(
                f"{where}: {name} must be a tensor or array of numbers, got {type(x).__name__}."
            ) from None
    if like is not None:
        t = t.to(dtype=like.dtype, device=like.device)
    elif not t.is_floating_point():
        t = t.to(torch.get_default_dtype())
    return t


def _check_finite(t: Tensor, name: str, where: str) -> None:
    if not bool(torch.isfinite(t).all()):
        bad = torch.nonzero(~torch.isfinite(t))[0].tolist()
        raise UserInputError(
            f"{where}: {name} contains NaN or inf (first at index {bad}); pass finite values."
        )


def _check_nonneg_float(value: Any, name: str, where: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise UserInputError(f"{where}: {name} must be a number, got {value!r}.") from None
    if not math.isfinite(out) or out < 0.0:
        raise UserInputError(f"{where}: {name} must be finite and >= 0, got {value!r}.")
    return out


def _check_positive(value: Any, name: str, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserInputError(f"{where}: {name} must be a number, got {value!r}.") from None
    if not math.isfinite(v) or v <= 0:
        raise UserInputError(f"{where}: {name} must be finite and > 0, got {value!r}.")
    return v


def _sym(a: Tensor) -> Tensor:
    return 0.5 * (a + a.transpose(-1, -2))


def _cholesky(a: Tensor, where: str, what: str) -> Tensor:
    """Cholesky factor; on failure retry with a growing diagonal jitter (up to 1e-4 x scale)."""
    L, info = torch.linalg.cholesky_ex(a)
    if int(info) == 0:
        return L
    n = a.shape[-1]
    eye = torch.eye(n, dtype=a.dtype, device=a.device)
    scale = float(torch.diagonal(a).abs().mean())
    scale = scale if scale > 0.0 else 1.0
    jitter = scale * torch.finfo(a.dtype).eps * n
    while jitter <= 1e-4 * scale:
        L, info = torch.linalg.cholesky_ex(a + jitter * eye)
        if int(info) == 0:
            return L
        jitter *= 10.0
    raise UserInputError(
        f"{where}: {what} is not positive definite even with a diagonal jitter of "
        f"1e-4 x its mean diagonal; check for NaNs, use float64, or increase the noise/"
        "regularisation terms."
    )


def condition_weights(
    mu: Tensor, S: Tensor, H: Tensor, y: Tensor, R: Tensor, where: str
) -> tuple[Tensor, Tensor]:
    """Gaussian conditioning of ``w ~ N(mu, S)`` on ``y ~ N(H w, R)`` (eqs. 2.17-2.19).

    Args:
        mu: (M,) prior mean; S: (M, M) prior covariance.
        H: (O, M) observation matrix; y: (O,) observed values; R: (O, O) noise covariance.
        where: the caller, for the error message.

    Returns:
        (mu_new (M,), S_new (M, M)): posterior mean and covariance (Joseph form, symmetric).
    """
    HS = H @ S  # (O, M)
    innov_cov = _sym(HS @ H.T + R)  # eq. 2.17, the bracket
    Lc = _cholesky(innov_cov, where, "the innovation covariance H Sigma_w H^T + sigma_obs")
    gain = torch.cholesky_solve(HS, Lc).T  # (M, O), eq. 2.17
    mu_new = mu + gain @ (y - H @ mu)  # eq. 2.18
    I_GH = torch.eye(mu.shape[0], dtype=mu.dtype, device=mu.device) - gain @ H
    S_new = I_GH @ S @ I_GH.T + gain @ R @ gain.T  # eq. 2.19, Joseph form
    return mu_new, _sym(S_new)


def _ridge_lambda(gram: Tensor, ridge: float) -> Tensor:
    return ridge * torch.diagonal(gram).mean()


def ridge_operator(phi: Tensor, ridge: float = 1e-6) -> Tensor:
    """Per-DoF least-squares operator of eq. 2.10, ``A = (Phi^T Phi + lambda I)^-1 Phi^T``.

    Args:
        phi: (T, J) basis values (``basis(z)``).
        ridge: relative ridge factor [-]; ``lambda = ridge * mean(diag(Phi^T Phi))``.

    Returns:
        A: (J, T), so that the weights of one DoF's trajectory ``y: (T,)`` are ``A @ y``.
    """
    where = "ridge_operator"
    ridge = _check_nonneg_float(ridge, "ridge", where)
    if phi.ndim != 2:
        raise UserInputError(f"{where}: phi must have shape (T, J), got {tuple(phi.shape)}.")
    gram = phi.T @ phi  # (J, J)
    J = gram.shape[0]
    gram = gram + _ridge_lambda(gram, ridge) * torch.eye(J, dtype=phi.dtype, device=phi.device)
    L, info = torch.linalg.cholesky_ex(gram)
    if int(info) != 0:
        raise UserInputError(
            f"{where}: Phi^T Phi + lambda I is singular (T={phi.shape[0]} time steps, "
            f"J={J} basis functions, ridge={ridge}); use ridge > 0, fewer basis functions "
            "or more time steps."
        )
    return torch.cholesky_solve(phi.T, L)  # (J, T)


def _check_trajectories(y: Any, name: str, where: str) -> Tensor:
    y = _to_float_tensor(y, name, where)
    if y.ndim != 3 or min(y.shape) < 1:
        raise UserInputError(
            f"{where}: {name} must have shape (K, T, D) with K, T, D >= 1, got "
            f"{tuple(y.shape)}; stack time-normalised trajectories along the first axis."
        )
    for k in range(y.shape[0]):
        if not bool(torch.isfinite(y[k]).all()):
            raise UserInputError(
                f"{where}: {name}[{k}] (demonstration {k}) contains NaN or inf; "
                "clean or drop that trajectory."
            )
    return y


def _phase_for(z: Tensor | None, T: int, like: Tensor, where: str) -> Tensor:
    if z is None:
        return linear_phase(T, dtype=like.dtype, device=like.device)
    z = _check_phase(_to_float_tensor(z, "z", where, like=like), where)
    if z.shape[0] != T:
        raise UserInputError(
            f"{where}: phase z has {z.shape[0]} entries but the trajectories have T={T} steps; "
            "pass one phase per time step (or z=None for linear 0..1)."
        )
    return z


def fit_weights(
    trajectories: Tensor, basis: Basis, *, z: Tensor | None = None, ridge: float = 1e-6
) -> Tensor:
    """Ridge-regression weights of each trajectory (eq. 2.10).

    Args:
        trajectories: (K, T, D) time-normalised trajectories [unit of y].
        basis: the basis (J functions per DoF).
        z: (T,) phase [-]; ``None`` means linear from 0 to 1.
        ridge: relative ridge factor, see the module docstring.

    Returns:
        w: (K, D*J) weights, DoF-major.
    """
    where = "fit_weights"
    y = _check_trajectories(trajectories, "trajectories", where)
    K, T, D = y.shape
    z = _phase_for(z, T, y, where)
    A = ridge_operator(basis(z), ridge)  # (J, T)
    return torch.einsum("jt,ktd->kdj", A, y).reshape(K, D * basis.n_basis)


def _regularised_cov(S: Tensor, mu: Tensor, reg: float) -> Tensor:
    scale = torch.diagonal(S).mean()
    tiny = torch.finfo(S.dtype).tiny
    if not bool(scale > tiny):
        scale = (mu**2).mean()
        if not bool(scale > tiny):
            scale = S.new_tensor(1.0)
    eye = torch.eye(S.shape[0], dtype=S.dtype, device=S.device)
    return _sym(S) + reg * scale * eye


def _floor_noise(sigma_y: Tensor, data_var: Tensor, floor: float) -> Tensor:
    """Floor per-DoF variances at ``floor * data_var`` (fallback 1 where data_var is 0)."""
    tiny = torch.finfo(sigma_y.dtype).tiny
    ref = torch.where(data_var > tiny, data_var, torch.ones_like(data_var))
    return torch.maximum(sigma_y, floor * ref).clamp_min(tiny)


# --------------------------------------------------------------------------- ProMP


class ProMP:
    """A Probabilistic Movement Primitive ``w ~ N(mu_w, Sigma_w)``, ``y_t = Psi_t w + eps_y``.

    Args:
        basis: basis over the phase (J functions, shared by all DoFs).
        mu_w: (D*J,) weight mean, DoF-major [unit of y].
        sigma_w: (D*J, D*J) weight covariance, symmetric PSD [unit^2].
        sigma_y: float or (D,) observation-noise variance per DoF, > 0 [unit^2].
        n_dofs: D, number of DoFs.
        duration: seconds from phase 0 to phase 1 at the nominal speed, > 0 [s].

    dtype and device are those of ``mu_w``; the other tensors are converted to them.
    Instances are immutable by convention: ``condition`` returns a new ProMP.
    """

    def __init__(
        self,
        basis: Basis,
        mu_w: Tensor,
        sigma_w: Tensor,
        sigma_y: float | Tensor,
        n_dofs: int,
        *,
        duration: float = 1.0,
    ):
        where = "ProMP"
        if not isinstance(basis, Basis):
            raise UserInputError(
                f"{where}: basis must be a GaussianBasis, VonMisesBasis or SequenceBasis, got "
                f"{type(basis).__name__}."
            )
        if isinstance(n_dofs, bool) or not isinstance(n_dofs, int) or n_dofs < 1:
            raise UserInputError(f"{where}: n_dofs must be a positive int, got {n_dofs!r}.")
        D, J = n_dofs, basis.n_basis
        M = D * J
        mu_w = _to_float_tensor(mu_w, "mu_w", where)
        if mu_w.shape != (M,):
            raise UserInputError(
                f"{where}: mu_w must have shape (D*J,) = ({M},) for D={D}, J={J}, got "
                f"{tuple(mu_w.shape)}; weights are DoF-major [w_dof0 (J), w_dof1 (J), ...]."
            )
        _check_finite(mu_w, "mu_w", where)
        sigma_w = _to_float_tensor(sigma_w, "sigma_w", where, like=mu_w)
        if sigma_w.shape != (M, M):
            raise UserInputError(
                f"{where}: sigma_w must have shape ({M}, {M}), got {tuple(sigma_w.shape)}."
            )
        _check_finite(sigma_w, "sigma_w", where)
        tol = math.sqrt(torch.finfo(mu_w.dtype).eps) * float(sigma_w.abs().max().clamp_min(1e-30))
        asym = float((sigma_w - sigma_w.T).abs().max())
        if asym > tol:
            raise UserInputError(
                f"{where}: sigma_w is not symmetric (max |S - S^T| = {asym:.3g}); pass a "
                "covariance matrix, e.g. 0.5 * (S + S.T)."
            )
        sigma_w = _sym(sigma_w)
        eig_min = float(torch.linalg.eigvalsh(sigma_w.detach())[0])
        if eig_min < -tol:
            raise UserInputError(
                f"{where}: sigma_w is not positive semi-definite (smallest eigenvalue "
                f"{eig_min:.3g}); pass a covariance matrix."
            )
        sigma_y = self._check_sigma_y(sigma_y, D, mu_w, where)
        self._set(basis, mu_w, sigma_w, sigma_y, D, _check_positive(duration, "duration", where))

    # -- construction helpers

    @staticmethod
    def _check_sigma_y(sigma_y: Any, D: int, like: Tensor, where: str) -> Tensor:
        s = _to_float_tensor(sigma_y, "sigma_y", where, like=like)
        if s.ndim == 0:
            s = s.expand(D).clone()
        if s.shape != (D,):
            raise UserInputError(
                f"{where}: sigma_y must be a float or have shape (D,) = ({D},), got "
                f"{tuple(s.shape)}."
            )
        if not bool(torch.isfinite(s).all()) or not bool((s > 0).all()):
            raise UserInputError(
                f"{where}: sigma_y (noise variance per DoF) must be finite and > 0, got "
                f"{s.tolist()}; use a small positive value such as 1e-6."
            )
        return s

    def _set(self, basis, mu_w, sigma_w, sigma_y, D: int, duration: float = 1.0):
        self._basis = basis
        self._mu_w = mu_w
        self._sigma_w = sigma_w
        self._sigma_y = sigma_y
        self._n_dofs = D
        self._duration = float(duration)

    @classmethod
    def _from_parts(cls, basis, mu_w, sigma_w, sigma_y, D, duration: float = 1.0) -> ProMP:
        """Trusted internal constructor (inputs already validated)."""
        obj = cls.__new__(cls)
        obj._set(basis, mu_w, sigma_w, sigma_y, D, duration)
        return obj

    def _with_weights(self, mu_w: Tensor, sigma_w: Tensor) -> ProMP:
        """This ProMP with another weight distribution (same basis, noise, duration)."""
        return ProMP._from_parts(
            self._basis, mu_w, sigma_w, self._sigma_y, self._n_dofs, self._duration
        )

    # -- properties

    @property
    def basis(self) -> Basis:
        return self._basis

    @property
    def mu_w(self) -> Tensor:
        """(D*J,) weight mean, DoF-major."""
        return self._mu_w

    @property
    def sigma_w(self) -> Tensor:
        """(D*J, D*J) weight covariance."""
        return self._sigma_w

    @property
    def sigma_y(self) -> Tensor:
        """(D,) observation-noise variance per DoF [unit^2]."""
        return self._sigma_y

    @property
    def duration(self) -> float:
        """Seconds from phase 0 to 1 at the nominal speed [s]."""
        return self._duration

    @property
    def n_dofs(self) -> int:
        return self._n_dofs

    @property
    def n_basis(self) -> int:
        return self._basis.n_basis

    @property
    def n_weights(self) -> int:
        return self._n_dofs * self._basis.n_basis

    @property
    def dtype(self) -> torch.dtype:
        return self._mu_w.dtype

    @property
    def device(self) -> torch.device:
        return self._mu_w.device

    def __repr__(self) -> str:
        return (
            f"ProMP(basis={self._basis!r}, n_dofs={self._n_dofs}, duration={self._duration:g} s, "
            f"dtype={self.dtype}, device={self.device})"
        )

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None):
        """Copy with tensors moved/cast (``dtype`` must be floating)."""
        if dtype is not None and not dtype.is_floating_point:
            raise UserInputError(f"ProMP.to: dtype must be floating, got {dtype}.")
        kw = {"device": device, "dtype": dtype}
        return ProMP._from_parts(
            self._basis,
            self._mu_w.to(**kw),
            self._sigma_w.to(**kw),
            self._sigma_y.to(**kw),
            self._n_dofs,
            self._duration,
        )

    # -- basis matrix and trajectory distribution

    def _phase(self, z: Any, where: str) -> Tensor:
        z = _to_float_tensor(z, "z", where, like=self._mu_w)
        if z.ndim == 0:
            z = z.reshape(1)
        z = _check_phase(z, where)
        # a stroke's phase runs from 0 to 1; outside, the normalised Gaussian basis
        # extrapolates without a word (a time step t passed as the phase); a rhythmic
        # (von Mises) basis is periodic, so any phase is one
        if not isinstance(self._basis, VonMisesBasis) and bool(
            ((z < -1e-9) | (z > 1 + 1e-9)).any()
        ):
            bad = z[(z < -1e-9) | (z > 1 + 1e-9)][:3].tolist()
            raise UserInputError(
                f"{where}: phase {bad} is outside [0, 1]; a phase is the fraction of the "
                "movement done (time step t of T is z = t / (T - 1))."
            )
        return z

    def _dz_dt(self, dz_dt: Any, T: int, where: str) -> Tensor:
        v = _to_float_tensor(dz_dt, "dz_dt", where, like=self._mu_w)
        if v.ndim == 0:
            v = v.expand(T)
        if v.shape != (T,):
            raise UserInputError(
                f"{where}: dz_dt must be a float or have shape (T,) = ({T},), got {tuple(v.shape)}."
            )
        _check_finite(v, "dz_dt", where)
        return v

    def _features(self, z: Tensor, dz_dt: Any, where: str) -> Tensor:
        """(T, P, J): P = 1 (positions) or 2 (positions, velocities)."""
        phi = self._basis(z)
        if dz_dt is None:
            return phi[:, None, :]
        v = self._dz_dt(dz_dt, z.shape[0], where)
        dphi = self._basis.derivative(z) * v[:, None]
        return torch.stack([phi, dphi], dim=1)

    def basis_matrix(self, z: Tensor, dz_dt: float | Tensor | None = None) -> Tensor:
        """Block-diagonal basis matrix Psi stacked over time (eqs. 2.9, 2.11).

        Args:
            z: (T,) phase [-].
            dz_dt: None, float or (T,) phase velocity [1/s]; if given, velocity rows are
                included.

        Returns:
            Psi: (T*D, D*J) time-major rows ``t*D + d``; with ``dz_dt`` (T*2D, D*J), rows
            ``t*2D + k`` with ``k < D`` positions and ``k >= D`` velocities.
        """
        where = "ProMP.basis_matrix"
        z = self._phase(z, where)
        F = self._features(z, dz_dt, where)  # (T, P, J)
        T, P, J = F.shape
        D = self._n_dofs
        eye = torch.eye(D, dtype=F.dtype, device=F.device)
        return torch.einsum("tpj,de->tpdej", F, eye).reshape(T * P * D, D * J)

    def trajectory_distribution(
        self, z: Tensor, dz_dt: float | Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Gaussian over the whole trajectory (eq. 2.15).

        Args:
            z: (T,) phase [-].
            dz_dt: None, float or (T,) phase velocity [1/s]; if given, velocities are
                included (state ``[q_t, qdot_t]`` per step).

        Returns:
            mean: (T, D) (or (T, 2D) with velocities).
            covariance: (T*D, T*D) time-major (or (T*2D, T*2D)), ``Psi Sigma_w Psi^T`` plus
            ``sigma_y`` on the position diagonal.
        """
        where = "ProMP.trajectory_distribution"
        z = self._phase(z, where)
        F = self._features(z, dz_dt, where)  # (T, P, J)
        T, P, J = F.shape
        D = self._n_dofs
        W = self._mu_w.reshape(D, J)
        mean = torch.einsum("tpj,dj->tpd", F, W).reshape(T, P * D)
        S4 = self._sigma_w.reshape(D, J, D, J)
        cov = torch.einsum("tpj,djek,sqk->tpdsqe", F, S4, F).reshape(T * P * D, T * P * D)
        noise = torch.cat([self._sigma_y, self._sigma_y.new_zeros((P - 1) * D)]).repeat(T)
        cov = _sym(cov) + torch.diag(noise)
        return mean, cov

    def marginals(self, z: Tensor, dz_dt: float | Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Per-step, per-DoF mean and variance (the diagonal of eq. 2.15).

        Args:
            z: (T,) phase [-].
            dz_dt: None, float or (T,) phase velocity [1/s] to include velocities.

        Returns:
            mean: (T, D) (or (T, 2D)); var: (T, D) (or (T, 2D)) including ``sigma_y`` on
            positions.
        """
        where = "ProMP.marginals"
        z = self._phase(z, where)
        F = self._features(z, dz_dt, where)  # (T, P, J)
        T, P, J = F.shape
        D = self._n_dofs
        W = self._mu_w.reshape(D, J)
        mean = torch.einsum("tpj,dj->tpd", F, W).reshape(T, P * D)
        blocks = torch.diagonal(self._sigma_w.reshape(D, J, D, J), dim1=0, dim2=2)  # (J, J, D)
        var = torch.einsum("tpj,jkd,tpk->tpd", F, blocks, F)
        var = var + torch.cat(
            [self._sigma_y[None], self._sigma_y.new_zeros(P - 1, D)], dim=0
        )  # (T, P, D)
        return mean, var.reshape(T, P * D)

    # -- sampling

    def _weight_factor(self) -> Tensor:
        """Square root ``L`` with ``L L^T = Sigma_w``: Cholesky, or eigh if Sigma_w is singular."""
        L, info = torch.linalg.cholesky_ex(self._sigma_w)
        if int(info) == 0:
            return L
        evals, evecs = torch.linalg.eigh(self._sigma_w)
        return evecs * evals.clamp_min(0.0).sqrt()

    def sample_weights(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """Weights ``w ~ N(mu_w, Sigma_w)``.

        Args:
            n: N, number of samples.
            generator: source of randomness (on the ProMP's device).

        Returns:
            w: (N, D*J), DoF-major.
        """
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise UserInputError(f"ProMP.sample: n must be a non-negative int, got {n!r}.")
        L = self._weight_factor()
        eps = torch.randn(
            n, self.n_weights, generator=generator, dtype=self.dtype, device=self.device
        )
        return self._mu_w + eps @ L.T

    def sample(
        self,
        n: int,
        z: Tensor,
        generator: torch.Generator | None = None,
        noise: bool = True,
    ) -> Tensor:
        """Trajectories from the ProMP.

        Args:
            n: N, number of samples.
            z: (T,) phase [-].
            generator: source of randomness (on the ProMP's device).
            noise: add ``eps_y ~ N(0, diag(sigma_y))`` per step (True: samples follow
                ``trajectory_distribution``; False: smooth ``Psi w``).

        Returns:
            y: (N, T, D).
        """
        z = self._phase(z, "ProMP.sample")
        w = self.sample_weights(n, generator)
        D, J = self._n_dofs, self.n_basis
        phi = self._basis(z)  # (T, J)
        y = torch.einsum("tj,ndj->ntd", phi, w.reshape(n, D, J))
        if noise:
            eps = torch.randn(y.shape, generator=generator, dtype=y.dtype, device=y.device)
            y = y + eps * self._sigma_y.sqrt()
        return y

    # -- conditioning

    def condition(
        self,
        z_obs: float | Tensor,
        y_obs: Tensor,
        sigma_obs: float | Tensor = 1e-6,
        dofs: int | Sequence[int] | None = None,
    ) -> ProMP:
        """Condition on (via-)point observations (eqs. 2.16-2.19); returns a new ProMP.

        Args:
            z_obs: float or (O,) phases of the observations [-].
            y_obs: (O, D_obs) or, for a single phase, (D_obs,) observed values [unit of y];
                ``D_obs = len(dofs)``.
            sigma_obs: observation-noise variance [unit^2], > 0: float, (D_obs,) per DoF,
                (O, D_obs) per observation and DoF, or (O, D_obs, D_obs) full covariance per
                observation.
            dofs: None (all DoFs), an int, or a sequence of distinct DoF indices that
                ``y_obs`` observes (e.g. only the x, y, z of an end position).

        Returns:
            The posterior ProMP (same basis, ``sigma_y``, dtype and device).
        """
        where = "ProMP.condition"
        D, J = self._n_dofs, self.n_basis
        like = self._mu_w

        dof_list = self._dof_list(dofs, where)
        Do = len(dof_list)

        # phases and values
        z = self._phase(z_obs, where)
        O = z.shape[0]
        y = _to_float_tensor(y_obs, "y_obs", where, like=like)
        if y.ndim == 1 and O == 1:
            y = y[None]
        if y.shape != (O, Do):
            raise UserInputError(
                f"{where}: y_obs must have shape (O, D_obs) = ({O}, {Do}) for {O} phase(s) and "
                f"dofs={dof_list}, got {tuple(y.shape)}."
            )
        _check_finite(y, "y_obs", where)

        # observation covariance R: (O*Do, O*Do), block diagonal over observations
        s = _to_float_tensor(sigma_obs, "sigma_obs", where, like=like)
        _check_finite(s, "sigma_obs", where)
        if s.ndim == 3:
            if s.shape != (O, Do, Do):
                raise UserInputError(
                    f"{where}: a full sigma_obs must have shape (O, D_obs, D_obs) = "
                    f"({O}, {Do}, {Do}), got {tuple(s.shape)}."
                )
            s = _sym(s)
            if not bool((torch.linalg.eigvalsh(s.detach()) > 0).all()):
                raise UserInputError(
                    f"{where}: each sigma_obs[o] must be positive definite (observation-noise "
                    "covariance); add a small positive diagonal."
                )
            R = torch.block_diag(*s.unbind(0))
        else:
            if s.ndim == 0 or s.shape == (Do,) or s.shape == (O, Do):
                s = s.expand(O, Do)
            else:
                raise UserInputError(
                    f"{where}: sigma_obs must be a float, (D_obs,) = ({Do},), (O, D_obs) = "
                    f"({O}, {Do}) or (O, D_obs, D_obs), got {tuple(s.shape)}."
                )
            if not bool((s > 0).all()):
                raise UserInputError(
                    f"{where}: sigma_obs (observation-noise variance) must be > 0, got "
                    f"{s.tolist()}; use a small positive value such as 1e-6 for a hard via-point."
                )
            R = torch.diag(s.reshape(O * Do))

        # stacked observation matrix H: rows o*Do + i observe DoF dof_list[i] at z[o]
        phi = self._basis(z)  # (O, J)
        sel = torch.eye(D, dtype=like.dtype, device=like.device)[dof_list]  # (Do, D)
        H = torch.einsum("oj,ie->oiej", phi, sel).reshape(O * Do, D * J)

        mu_new, S_new = condition_weights(self._mu_w, self._sigma_w, H, y.reshape(O * Do), R, where)
        return self._with_weights(mu_new, S_new)

    def _dof_list(self, dofs: Any, where: str) -> list[int]:
        """``dofs`` (None: all, an int, or distinct ints) as a checked list."""
        D = self._n_dofs  # noqa: N806
        if dofs is None:
            return list(range(D))
        if isinstance(dofs, int) and not isinstance(dofs, bool):
            dof_list = [dofs]
        else:
            try:
                dof_list = [int(d) for d in dofs]
            except (TypeError, ValueError):
                raise UserInputError(
                    f"{where}: dofs must be None, an int or a sequence of ints, got {dofs!r}."
                ) from None
        if not dof_list or len(set(dof_list)) != len(dof_list):
            raise UserInputError(
                f"{where}: dofs must be non-empty and without repeats, got {dof_list}."
            )
        bad = [d for d in dof_list if not 0 <= d < D]
        if bad:
            raise UserInputError(
                f"{where}: dofs {bad} are out of range for a ProMP with D={D} DoFs "
                f"(valid: 0..{D - 1})."
            )
        return dof_list

    def condition_state(
        self,
        z: float | Tensor,
        position: Tensor | None = None,
        velocity: Tensor | None = None,
        sigma_obs: float | Tensor = 1e-6,
        dz_dt: float | Tensor | None = None,
        dofs: int | Sequence[int] | None = None,
    ) -> ProMP:
        """Condition on several via points at once, each on its position, its velocity or
        both (eqs. 2.16-2.19 with the velocity rows of eq. 2.11); returns a new ProMP.

        Args:
            z: float or (O,) phases of the via points [-].
            position: None or (O, D) (or (D,) for one point) positions [unit of y].
            velocity: None or (O, D) (or (D,)) velocities [unit of y / s] at the phase speed
                ``dz_dt``.
            sigma_obs: observation-noise variance, > 0: a float, (O,) one per via point,
                or (O, 2) per point for [position, velocity] [unit^2, (unit/s)^2].
            dz_dt: phase speed [1/s] of the velocities, a float or (O,); None: the nominal
                ``1 / duration``.
            dofs: None (all DoFs), an int or distinct ints: the DoFs observed; position and
                velocity then have D_obs = len(dofs) columns.
        """
        where = "ProMP.condition_state"
        if position is None and velocity is None:
            raise UserInputError(f"{where}: give a position, a velocity or both.")
        zz = self._phase(z, where)
        dof_list = self._dof_list(dofs, where)
        O, D = zz.shape[0], len(dof_list)  # D: the observed DoFs
        like = self._mu_w
        speed = self._dz_dt(self.phase_speed if dz_dt is None else dz_dt, O, where)

        def values(v: Any, name: str) -> Tensor | None:
            if v is None:
                return None
            t = _to_float_tensor(v, name, where, like=like)
            if t.ndim == 1 and O == 1:
                t = t[None]
            if t.shape != (O, D):
                raise UserInputError(
                    f"{where}: {name} must have shape (O, D_obs) = ({O}, {D}) for {O} via "
                    f"point(s) and dofs={dof_list}, got {tuple(t.shape)}."
                )
            _check_finite(t, name, where)
            return t

        parts = [values(position, "position"), values(velocity, "velocity")]
        s = _to_float_tensor(sigma_obs, "sigma_obs", where, like=like)
        if s.ndim == 0 or s.shape == (O,):
            s = s.reshape(-1, 1).expand(O, 2)
        if s.shape != (O, 2):
            raise UserInputError(
                f"{where}: sigma_obs must be a float, (O,) = ({O},) or (O, 2) = ({O}, 2) "
                f"([position, velocity] per via point), got {tuple(s.shape)}."
            )
        if not bool(torch.isfinite(s).all()) or not bool((s > 0).all()):
            raise UserInputError(
                f"{where}: sigma_obs (observation-noise variance) must be finite and > 0, got "
                f"{s.tolist()}; use a small positive value such as 1e-6 for a hard via point."
            )
        F = self._features(zz, speed, where)  # (O, 2, J): positions, velocities
        eye = torch.eye(self._n_dofs, dtype=like.dtype, device=like.device)[dof_list]
        rows, ys, noise = [], [], []
        for k, v in enumerate(parts):
            if v is not None:
                rows.append(torch.einsum("oj,de->odej", F[:, k], eye).reshape(O * D, -1))
                ys.append(v.reshape(O * D))
                noise.append(s[:, k].repeat_interleave(D))
        H, y = torch.cat(rows), torch.cat(ys)
        mu_new, S_new = condition_weights(
            self._mu_w, self._sigma_w, H, y, torch.diag(torch.cat(noise)), where
        )
        return self._with_weights(mu_new, S_new)

    # -- time

    @property
    def phase_speed(self) -> float:
        """dz/dt at the nominal speed, ``1 / duration`` [1/s]."""
        return 1.0 / self._duration

    def time_scaled(self, factor: float) -> ProMP:
        """The same path in ``factor`` times the duration (velocities divided by it)."""
        factor = _check_positive(factor, "factor", "ProMP.time_scaled")
        return ProMP._from_parts(
            self._basis,
            self._mu_w,
            self._sigma_w,
            self._sigma_y,
            self._n_dofs,
            self._duration * factor,
        )

    def phase_profile(self, speed: Any, dt: float) -> PhaseProfile:
        """Phases and phase speeds of an execution at a time-varying speed.

        Args:
            speed: (S,) relative speed per time step of length ``dt`` (1 = nominal, > 0),
                held until the phase reaches 1 (the last value repeats if it is short; values
            past the step where the phase reaches 1 are not used).
            dt: time step [s], > 0.

        Returns:
            `PhaseProfile` (t, z, dz_dt), each (T,): times [s], ``z_0 = 0``,
            ``z_{k+1} = z_k + speed_k dt / duration`` ending exactly at 1 (the last step
            shortened, so t ends at the time the phase reaches 1), and phase speeds [1/s];
            pass z to ``sample``, z and dz_dt to ``trajectory_distribution`` or
            ``marginals`` (velocities in [unit/s]).
        """
        where = "ProMP.phase_profile"
        dt = _check_positive(dt, "dt", where)
        v = _to_float_tensor(speed, "speed", where, like=self._mu_w)
        if v.ndim > 1:
            raise UserInputError(
                f"{where}: speed must be a 1-D sequence (one relative speed per step), got "
                f"shape {tuple(v.shape)}."
            )
        v = v.reshape(-1)
        if v.numel() == 0 or not bool(torch.isfinite(v).all()) or not bool((v > 0).all()):
            raise UserInputError(
                f"{where}: speed must be a non-empty sequence of finite values > 0 (1 = the "
                "nominal speed)."
            )
        step = v * dt / self._duration
        short = 1.0 - float(step.sum())
        if short > 0:  # hold the last speed until the phase reaches 1
            extra = math.ceil(short / float(step[-1]) + 1e-9)
            if extra > _MAX_PROFILE_STEPS:
                raise UserInputError(
                    f"{where}: at the last speed {float(v[-1]):g} the phase needs {extra} more "
                    f"steps of dt={dt:g} s to reach 1 (more than {_MAX_PROFILE_STEPS}); "
                    "check the units of speed (relative, 1 = nominal) and dt [s]."
                )
            v = torch.cat([v, v[-1].expand(extra)])
            step = torch.cat([step, step[-1].expand(extra)])
        z = torch.cat([step.new_zeros(1), step.cumsum(0)])
        k = int((z < 1.0 - 1e-12).sum())  # z[k] is the first phase at or past 1
        z = torch.cat([z[:k], z.new_ones(1)])  # the last step shortened to end at 1
        dz_dt = torch.cat([v[:k], v[k - 1 : k]])  # the last step's speed at the end
        t = torch.cat([z.new_zeros(1), (z.diff() * self._duration / dz_dt[:-1]).cumsum(0)])
        return PhaseProfile(t, z, dz_dt / self._duration)

    # -- learning

    @classmethod
    def fit(
        cls,
        trajectories: Tensor,
        basis: Basis,
        *,
        z: Tensor | None = None,
        ridge: float = 1e-6,
        sigma_w_reg: float = 1e-6,
        sigma_y: float | Tensor | None = None,
        sigma_y_floor: float = 1e-8,
    ) -> ProMP:
        """Learn a ProMP from demonstrations by ridge regression + maximum likelihood.

        Args:
            trajectories: (K, T, D) time-normalised demonstrations [unit of y].
            basis: basis over the phase (J functions per DoF).
            z: (T,) phase of the time steps [-]; ``None`` means linear from 0 to 1.
            ridge: relative ridge factor of eq. 2.10 (``lambda = ridge * mean diag(Phi^T Phi)``).
            sigma_w_reg: relative regulariser added to the ML weight covariance,
                ``sigma_w_reg * mean(diag(Sigma_w)) * I``; keeps Sigma_w invertible for
                few demonstrations.
            sigma_y: float or (D,) noise variance [unit^2]; ``None``: ML residual variance
                per DoF.
            sigma_y_floor: lower bound of an estimated ``sigma_y``, relative to the DoF's
                variance over all demonstrations and time steps.

        Returns:
            The fitted ProMP (dtype/device of ``trajectories``).
        """
        where = "ProMP.fit"
        y = _check_trajectories(trajectories, "trajectories", where)
        if not isinstance(basis, Basis):
            raise UserInputError(
                f"{where}: basis must be a GaussianBasis, VonMisesBasis or SequenceBasis, got "
                f"{type(basis).__name__}."
            )
        sigma_w_reg = _check_nonneg_float(sigma_w_reg, "sigma_w_reg", where)
        sigma_y_floor = _check_nonneg_float(sigma_y_floor, "sigma_y_floor", where)
        K, T, D = y.shape
        if K < 2:
            warnings.warn(
                f"{where}: one demonstration: the weight covariance is only the regulariser "
                "sigma_w_reg (a ProMP with almost no variance); fit at least 2",
                stacklevel=2,
            )
        J = basis.n_basis
        z = _phase_for(z, T, y, where)
        phi = basis(z)  # (T, J)
        A = ridge_operator(phi, ridge)  # (J, T)
        W = torch.einsum("jt,ktd->kdj", A, y)  # (K, D, J)
        w = W.reshape(K, D * J)
        mu_w = w.mean(dim=0)
        dw = w - mu_w
        sigma_w = _regularised_cov(dw.T @ dw / K, mu_w, sigma_w_reg)
        if sigma_y is None:
            resid = y - torch.einsum("tj,kdj->ktd", phi, W)  # (K, T, D)
            s_y = (resid**2).mean(dim=(0, 1))
            data_var = y.reshape(K * T, D).var(dim=0, correction=0)
            s_y = _floor_noise(s_y, data_var, sigma_y_floor)
        else:
            s_y = cls._check_sigma_y(sigma_y, D, mu_w, where)
        return cls._from_parts(basis, mu_w, sigma_w, s_y, D)

    @classmethod
    def from_samples(
        cls,
        samples: Tensor,
        basis: Basis,
        *,
        z: Tensor | None = None,
        ridge: float = 1e-6,
        sigma_w_reg: float = 1e-6,
        sigma_y: float | Tensor | None = None,
        sigma_y_floor: float = 1e-8,
    ) -> ProMP:
        """ML ProMP of trajectory samples, e.g. of an optimised trajectory distribution
        (seed section 4.1); identical to ``fit``.

        Args:
            samples: (N, T, D) trajectory samples [unit of y].
            basis, z, ridge, sigma_w_reg, sigma_y, sigma_y_floor: as in ``fit``.
        """
        return cls.fit(
            samples,
            basis,
            z=z,
            ridge=ridge,
            sigma_w_reg=sigma_w_reg,
            sigma_y=sigma_y,
            sigma_y_floor=sigma_y_floor,
        )

    @classmethod
    def from_gaussian(
        cls,
        mean: Tensor,
        covariance: Tensor,
        basis: Basis,
        *,
        z: Tensor | None = None,
        ridge: float = 1e-6,
        sigma_w_reg: float = 1e-6,
        sigma_y: float | Tensor | None = None,
        sigma_y_floor: float = 1e-8,
    ) -> ProMP:
        """Closed-form projection of a trajectory Gaussian onto the basis.

        ``mu_w = A mu`` and ``Sigma_w = A Sigma A^T`` with the per-DoF least-squares
        operator ``A = (Phi^T Phi + lambda I)^-1 Phi^T`` (see the module docstring).

        Args:
            mean: (T, D) trajectory mean [unit of y].
            covariance: (T*D, T*D) trajectory covariance, time-major (index ``t*D + d``)
                [unit^2].
            basis: basis over the phase (J functions per DoF).
            z: (T,) phase [-]; ``None`` means linear from 0 to 1.
            ridge, sigma_w_reg, sigma_y_floor: as in ``fit``.
            sigma_y: float or (D,) noise variance [unit^2]; ``None``: the expected squared
                projection residual per DoF (population version of ``fit``'s estimate).

        Returns:
            The ProMP (dtype/device of ``mean``).
        """
        where = "ProMP.from_gaussian"
        mu = _to_float_tensor(mean, "mean", where)
        if mu.ndim != 2 or min(mu.shape) < 1:
            raise UserInputError(f"{where}: mean must have shape (T, D), got {tuple(mu.shape)}.")
        _check_finite(mu, "mean", where)
        T, D = mu.shape
        C = _to_float_tensor(covariance, "covariance", where, like=mu)
        if C.shape != (T * D, T * D):
            raise UserInputError(
                f"{where}: covariance must have shape (T*D, T*D) = ({T * D}, {T * D}) for a "
                f"mean of shape ({T}, {D}), got {tuple(C.shape)}; flatten time-major "
                "(index t*D + d)."
            )
        _check_finite(C, "covariance", where)
        tol = math.sqrt(torch.finfo(C.dtype).eps) * float(C.abs().max().clamp_min(1e-30))
        asym = float((C - C.T).abs().max())
        if asym > tol:
            raise UserInputError(
                f"{where}: covariance is not symmetric (max |C - C^T| = {asym:.3g})."
            )
        if not isinstance(basis, Basis):
            raise UserInputError(
                f"{where}: basis must be a GaussianBasis, VonMisesBasis or SequenceBasis, got "
                f"{type(basis).__name__}."
            )
        sigma_w_reg = _check_nonneg_float(sigma_w_reg, "sigma_w_reg", where)
        sigma_y_floor = _check_nonneg_float(sigma_y_floor, "sigma_y_floor", where)
        J = basis.n_basis
        z = _phase_for(z, T, mu, where)
        phi = basis(z)  # (T, J)
        A = ridge_operator(phi, ridge)  # (J, T)
        C4 = _sym(C).reshape(T, D, T, D)
        mu_w = torch.einsum("jt,td->dj", A, mu).reshape(D * J)
        S = torch.einsum("jt,tdse,ks->djek", A, C4, A).reshape(D * J, D * J)
        sigma_w = _regularised_cov(S, mu_w, sigma_w_reg)
        if sigma_y is None:
            Rm = torch.eye(T, dtype=mu.dtype, device=mu.device) - phi @ A  # (T, T), I - P
            Cdd = torch.diagonal(C4, dim1=1, dim2=3)  # (T, T, D)
            r_mean = Rm @ mu  # (T, D)
            r_var = torch.einsum("ts,sud,tu->td", Rm, Cdd, Rm)  # diag of (I-P) C_dd (I-P)^T
            s_y = (r_mean**2 + r_var).mean(dim=0)
            var_t = torch.diagonal(Cdd, dim1=0, dim2=1).T  # (T, D)
            data_var = var_t.mean(dim=0) + mu.var(dim=0, correction=0)
            s_y = _floor_noise(s_y, data_var, sigma_y_floor)
        else:
            s_y = cls._check_sigma_y(sigma_y, D, mu_w, where)
        return cls._from_parts(basis, mu_w, sigma_w, s_y, D)

    # -- persistence

    def state_dict(self) -> dict:
        """Plain containers and tensors only (``torch.load(weights_only=True)`` can read it)."""
        return {
            "format": _FORMAT,
            "version": _VERSION,
            "basis": self._basis.state_dict(),
            "n_dofs": self._n_dofs,
            "mu_w": self._mu_w.detach().clone(),
            "sigma_w": self._sigma_w.detach().clone(),
            "sigma_y": self._sigma_y.detach().clone(),
            "duration": self._duration,
        }

    @classmethod
    def from_state_dict(cls, d: dict, where: str = "ProMP.from_state_dict") -> ProMP:
        """Rebuild (and re-validate) a ProMP from ``state_dict()``."""
        if not isinstance(d, dict) or d.get("format") != _FORMAT:
            raise UserInputError(
                f"{where}: not a ProMP state dict (expected key 'format' == {_FORMAT!r}); "
                "pass the output of ProMP.state_dict() or a file written by ProMP.save()."
            )
        if d.get("version") != _VERSION:
            raise UserInputError(
                f"{where}: unsupported ProMP state-dict version {d.get('version')!r} "
                f"(this code reads version {_VERSION})."
            )
        missing = [k for k in ("basis", "n_dofs", "mu_w", "sigma_w", "sigma_y") if k not in d]
        if missing:
            raise UserInputError(f"{where}: ProMP state dict lacks keys {missing}.")
        basis = basis_from_state_dict(d["basis"])
        # files written before durations existed run their phase in 1 s
        duration = d.get("duration", 1.0)
        return cls(
            basis, d["mu_w"], d["sigma_w"], d["sigma_y"], int(d["n_dofs"]), duration=duration
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write ``state_dict()`` (tensors on CPU) with ``torch.save``."""
        sd = self.state_dict()
        for k in ("mu_w", "sigma_w", "sigma_y"):
            sd[k] = sd[k].cpu()
        torch.save(sd, path)

    @classmethod
    def load(cls, path: str | os.PathLike, map_location: Any = "cpu") -> ProMP:
        """Read a ProMP written by ``save`` (with ``torch.load(weights_only=True)``).

        Args:
            path: file written by ``ProMP.save``.
            map_location: device for the tensors, as in ``torch.load``.
        """
        where = f"ProMP.load({os.fspath(path)!r})"
        if not os.path.isfile(path):
            raise UserInputError(f"{where}: file not found; check the path.")
        try:
            d = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as err:  # unpickling errors have many types
            raise UserInputError(
                f"{where}: could not read the file as a ProMP ({type(err).__name__}: {err})."
            ) from None
        return cls.from_state_dict(d, where=where)
