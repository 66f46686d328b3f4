"""Constrained ProMPs (CPMP): the KL-closest ProMP whose positions avoid obstacles with
high probability.

After Frank, Paraschos, van der Smagt and Cseke, "Constrained Probabilistic Movement
Primitives for Robot Trajectory Adaptation" (IEEE T-RO 2021, arXiv 2101.12561), written
from the idea of the paper, not from its code.

Problem. The demonstrations give a ProMP with weights d_w = N(mu_w0, Sigma_w0) (full
covariance over all DoFs' weights, `ProMP.fit`). CPMP looks for the adaptation
q_w = N(mu_w, Sigma_w) that solves

    minimise KL(q_w || d_w)
    subject to P(sdf(x_t) - r <= 0) <= alpha   for every step t = 0..T-1,

where x_t ~ N(Phi_t mu_w, Phi_t Sigma_w Phi_t^T + Sigma_y) is the position marginal at phase
z_t = t / (T - 1), r the safety radius and Sigma_y = diag(sigma_y) the demos' (fixed)
observation noise. Trajectories are flattened time-major (index t * D + d) and weights
DoF-major (index d * J + j), as everywhere in the package.

Unscented chance constraint. The distance s_t = sdf(x_t) - r is pushed through the 2D + 1
sigma points of N(m_x, P_x): m_x and m_x +- sqrt(D + kappa) times the columns of
chol(P_x), with weights kappa / (D + kappa) and 1 / (2 (D + kappa)). Their weighted mean
and standard deviation, m_t and sigma_t, give the Gaussian estimate
P_t = Phi(-m_t / sigma_t) (`collision_probability`).

Choices that are ours (the paper leaves room or does it differently):

* **Margin form.** The constraint is enforced as g_t = (z_alpha sigma_t - m_t) / ell <= 0
  with z_alpha = Phi^{-1}(1 - alpha), which is the same set as P_t <= alpha but keeps a
  useful gradient deep inside an obstacle, where Phi(-m / sigma) saturates at 1. ell is
  the demos' positional standard deviation (root mean marginal variance), so g is unit
  free and the tolerances mean the same in mm or rad.
* **Whitened parameters.** We optimise in the coordinates of d_w: mu_w = mu_w0 + L0 a,
  chol(Sigma_w) = L0 C with L0 = chol(Sigma_w0) and C lower triangular with a
  log-parameterised diagonal (C = tril(B, -1) + diag(exp(c))). L0 C is itself the
  Cholesky factor of Sigma_w (a product of lower-triangular factors with a positive
  diagonal), and the KL is KL = 1/2 (||C||_F^2 + ||a||^2 - M - 2 sum_i c_i) exactly.
  Few demonstrations make Sigma_w0 nearly singular (sigma_w_reg fills the rest); in these
  coordinates the objective's Hessian is well conditioned anyway. The start is d_w itself
  (a = 0, C = I).
* **Solver.** PHR augmented Lagrangian for the T inequalities,
  L = KL + 1/(2 rho) sum_t (max(0, lambda_t + rho g_t)^2 - lambda_t^2), with
  `torch.optim.LBFGS` (strong Wolfe line search) as the inner solver, gradients through
  the sdf by autograd, multipliers lambda_t <- max(0, lambda_t + rho g_t) after every inner
  solve and rho multiplied by ``rho_growth`` whenever the violation did not fall to a
  quarter. Deterministic: no sampling anywhere.
* **Stopping.** "converged": max_t g_t <= tol and the KL changed by at most
  kl_tol * max(1, KL) over the last outer iteration; "infeasible": still violated when rho
  has reached rho_max or the outer iterations are used up; "max_iterations": feasible but
  the KL still moving at the last outer iteration.
* **Fixed noise.** sigma_y is not optimised (it is the demos' residual noise, not part of
  the weights), so a clearance smaller than about z_alpha sqrt(sigma_y) is infeasible.
* Start and goal are not constrained: the KL keeps them close to the demos' unless an
  obstacle is there.
* kappa defaults to max(3 - D, 0) (Julier's choice for Gaussians, clipped so that no weight
  is negative).

Limits. The feasible set is not convex (an obstacle can be passed on either side), so the
result is a local optimum: the side is picked by the first inner solve. An obstacle
centred exactly on the demos' mean path (as in the letter scenes) is a symmetric point
where the distance's gradient vanishes; a large initial ``rho`` can then shrink the
variance before the mean moves and end "infeasible" (the small default escapes it on the
LASA letter scenes). With few
demonstrations Sigma_w0 is nearly low rank, so lowering the variance near an obstacle
lowers it along the demos' few global modes, also far from the obstacle.
"""

from __future__ import annotations

import math
import numbers
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Optional

import torch
from torch import Tensor
from tqdm.auto import tqdm

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError, check_integer, check_number
from torch_demoopt.promp.basis import GaussianBasis, linear_phase
from torch_demoopt.promp.pipeline import trajectory_gaussian
from torch_demoopt.promp.promp import ProMP

__all__ = [
    "CPMPConfig",
    "CPMPResult",
    "collision_probability",
    "constrained_promp",
    "fit_demos_promp",
    "step_marginals",
    "unscented_distance_moments",
    "validate",
    "weight_kl",
]

SDF = Callable[[Tensor], Tensor]
# after every outer iteration: (iteration, that iteration's history entries, q at T steps)
Callback = Callable[[int, dict, TrajectoryGaussian], None]
STATUSES = ("converged", "max_iterations", "infeasible")


@dataclass
class CPMPConfig:
    """Parameters of CPMP (usable as a Hydra schema; names would be `cpmp.*`).

    alpha: largest collision probability allowed at every step, in (0, 0.5).
    n_basis: J, Gaussian basis functions per DoF, >= 2; null: J = T (conf/promp/default.yaml).
    width: basis width h [phase^2]; null: the basis default (spacing of the centres^2).
    ridge: relative ridge factor of the weight regression (eq. 2.10), >= 0.
    sigma_w_reg: relative regulariser of the demos' weight covariance, > 0 (it must be
        invertible for the KL).
    outer_iterations: cap on augmented-Lagrangian (multiplier) updates, >= 1.
    inner_iterations: cap on L-BFGS iterations per outer iteration, >= 1.
    history_size: L-BFGS memory, >= 1.
    tol: feasibility tolerance on max_t g_t (unit free, see the module docstring), >= 0.
    kl_tol: relative change of the KL between outer iterations counted as converged, >= 0.
    rho: initial penalty weight [nats per unit g^2], > 0.
    rho_growth: factor applied to rho when the violation did not drop to a quarter, >= 1.
    rho_max: cap on rho, >= rho.
    kappa: unscented-transform spread, >= 0; null: max(3 - D, 0).

    The progress bar is an argument of `constrained_promp`, not a parameter, as for
    `optimize` and `stomp` (the entry point sets it from ``logger.progress``).
    """

    alpha: float = 1e-3
    n_basis: Optional[int] = None  # noqa: UP045 - OmegaConf needs typing.Optional
    width: Optional[float] = None  # noqa: UP045
    ridge: float = 1e-6
    sigma_w_reg: float = 1e-6
    outer_iterations: int = 30
    inner_iterations: int = 100
    history_size: int = 20
    tol: float = 1e-3
    kl_tol: float = 1e-3
    rho: float = 10.0
    rho_growth: float = 10.0
    rho_max: float = 1e8
    kappa: Optional[float] = None  # noqa: UP045


@dataclass
class CPMPResult:
    """What `constrained_promp` returns.

    promp: the adapted ProMP q_w (same basis and sigma_y as the demos').
    demos_promp: the demos' ProMP d_w it was adapted from.
    distribution: q at the T steps, mean (T, D), covariance (T*D, T*D) time-major.
    kl: KL(q_w || d_w) over the weights [nats].
    probabilities: (T,) unscented collision probability P_t of every step.
    margins: (T,) m_t - z_alpha sigma_t [world units]; >= 0 where the constraint holds.
    max_violation: max_t max(0, z_alpha sigma_t - m_t) [world units].
    multipliers: (T,) final Lagrange multipliers lambda_t.
    history: per-outer-iteration tensors (iterations,): "kl" [nats], "max_violation"
        [world units], "max_probability", "rho", "multiplier_max", "inner_iterations".
    iterations: outer iterations done.
    seconds: wall-clock time of the solve [s], without the time spent in the callback.
    status: "converged", "max_iterations" or "infeasible" (module docstring).
    """

    promp: ProMP
    demos_promp: ProMP
    distribution: TrajectoryGaussian
    kl: float
    probabilities: Tensor
    margins: Tensor
    max_violation: float
    multipliers: Tensor
    history: dict[str, Tensor]
    iterations: int
    seconds: float
    status: str
    config: CPMPConfig = field(repr=False, default_factory=CPMPConfig)

    @property
    def mu_w(self) -> Tensor:
        """(D*J,) adapted weight mean."""
        return self.promp.mu_w

    @property
    def sigma_w(self) -> Tensor:
        """(D*J, D*J) adapted weight covariance."""
        return self.promp.sigma_w

    @property
    def converged(self) -> bool:
        return self.status == "converged"


# ---------------------------------------------------------------- validation
def validate(config: CPMPConfig) -> None:
    """Check every parameter; raise UserInputError naming the key, the value and the range."""
    if not isinstance(config, CPMPConfig):
        raise UserInputError(
            f"config must be a CPMPConfig (or None for the defaults), got {type(config).__name__}"
        )
    check_number(config.alpha, "cpmp.alpha", 0.0, True, 0.5, True)
    if config.n_basis is not None:
        check_integer(config.n_basis, "cpmp.n_basis", 2)
    if config.width is not None:
        check_number(config.width, "cpmp.width", 0.0, True)
    check_number(config.ridge, "cpmp.ridge", 0.0, False)
    check_number(config.sigma_w_reg, "cpmp.sigma_w_reg", 0.0, True)
    check_integer(config.outer_iterations, "cpmp.outer_iterations", 1)
    check_integer(config.inner_iterations, "cpmp.inner_iterations", 1)
    check_integer(config.history_size, "cpmp.history_size", 1)
    check_number(config.tol, "cpmp.tol", 0.0, False)
    check_number(config.kl_tol, "cpmp.kl_tol", 0.0, False)
    check_number(config.rho, "cpmp.rho", 0.0, True)
    check_number(config.rho_growth, "cpmp.rho_growth", 1.0, False)
    check_number(config.rho_max, "cpmp.rho_max", 0.0, True)
    if config.rho_max < config.rho:
        raise UserInputError(
            f"cpmp.rho_max={config.rho_max} must be >= cpmp.rho={config.rho} (the initial penalty)"
        )
    if config.kappa is not None:
        check_number(config.kappa, "cpmp.kappa", 0.0, False)


def _check_demos(demos) -> Tensor:
    if not isinstance(demos, Tensor):
        try:
            demos = torch.as_tensor(demos, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError):
            raise UserInputError(
                f"demos must be a (K, T, D) tensor of positions, got {type(demos).__name__}"
            ) from None
    if not demos.is_floating_point():
        demos = demos.to(torch.float64)
    if demos.dim() != 3 or demos.shape[0] < 2 or demos.shape[1] < 2 or demos.shape[2] < 1:
        raise UserInputError(
            f"demos must have shape (K, T, D) with K >= 2 demonstrations, T >= 2 steps and "
            f"D >= 1 DoFs, got {tuple(demos.shape)}"
        )
    if not bool(torch.isfinite(demos).all()):
        k = int(torch.nonzero(~torch.isfinite(demos))[0, 0])
        raise UserInputError(f"demos[{k}] (demonstration {k}) contains NaN or inf")
    return demos


def _check_sdf(sdf) -> None:
    if not callable(sdf):
        raise UserInputError(
            f"sdf must be a callable (..., D) points -> (...) signed distances, got "
            f"{type(sdf).__name__}"
        )


def _check_radius(safety_radius) -> float:
    if (
        isinstance(safety_radius, bool)
        or not isinstance(safety_radius, numbers.Real)
        or not math.isfinite(safety_radius)
        or safety_radius < 0
    ):
        raise UserInputError(
            f"safety_radius={safety_radius!r} must be a finite number >= 0 [world units]"
        )
    return float(safety_radius)


def _z_alpha(alpha: float) -> float:
    """Phi^{-1}(1 - alpha)."""
    return statistics.NormalDist().inv_cdf(1.0 - alpha)


def _default_kappa(D: int, kappa: float | None) -> float:  # noqa: N803
    return max(3.0 - D, 0.0) if kappa is None else float(kappa)


# ----------------------------------------------------------- unscented moments
def _factor(cov: Tensor, what: str) -> Tensor:
    """Batched Cholesky factor; retried with a small relative jitter (round-off only)."""
    chol, info = torch.linalg.cholesky_ex(cov)
    if not bool((info > 0).any()):
        return chol
    eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
    scale = cov.diagonal(dim1=-2, dim2=-1).mean(-1).abs().clamp_min(torch.finfo(cov.dtype).tiny)
    jitter = 10.0 * cov.shape[-1] * torch.finfo(cov.dtype).eps
    while jitter <= 1e-6:
        chol, info = torch.linalg.cholesky_ex(cov + jitter * scale[..., None, None] * eye)
        if not bool((info > 0).any()):
            return chol
        jitter *= 10.0
    raise UserInputError(
        f"{what} is not positive definite even with a relative jitter of 1e-6; check for NaN "
        "or use float64 and a larger sigma_w_reg"
    )


def unscented_distance_moments(
    mean: Tensor,
    cov: Tensor,
    sdf: SDF,
    kappa: float | None = None,
    safety_radius: float = 0.0,
) -> tuple[Tensor, Tensor]:
    """Mean and standard deviation of sdf(x) - r for x ~ N(mean, cov), unscented.

    Args:
        mean: (..., D) position means [world units].
        cov: (..., D, D) position covariances [world units^2], positive definite.
        sdf: (..., D) -> (...) signed distance, positive outside obstacles [world units].
        kappa: spread of the sigma points, >= 0; None: max(3 - D, 0).
        safety_radius: r [world units] subtracted from the distance.
    Returns:
        m (...) and sigma (...) [world units]; differentiable w.r.t. mean and cov.
    """
    D = mean.shape[-1]  # noqa: N806
    k = _default_kappa(D, kappa)
    chol = _factor(cov, "a position covariance")
    offsets = math.sqrt(D + k) * chol.mT  # (..., D, D): row i = column i of chol
    centre = mean[..., None, :]
    points = torch.cat([centre, centre + offsets, centre - offsets], dim=-2)  # (..., 2D+1, D)
    f = sdf(points)
    if tuple(f.shape) != tuple(points.shape[:-1]):
        raise UserInputError(
            f"sdf must map points of shape (..., D) to distances (...); for points of shape "
            f"{tuple(points.shape)} it returned {tuple(f.shape)}"
        )
    f = f.to(mean.dtype) - safety_radius
    if not bool(torch.isfinite(f).all()):
        raise UserInputError("sdf returned NaN or inf at the sigma points")
    w = mean.new_full((2 * D + 1,), 0.5 / (D + k))
    w[0] = k / (D + k)
    m = (w * f).sum(-1)
    var = (w * (f - m[..., None]).square()).sum(-1)
    # sqrt has an infinite slope at 0 (a flat sdf); the floor is far below any real spread
    scale = cov.diagonal(dim1=-2, dim2=-1).mean(-1).detach()
    tiny = (torch.finfo(mean.dtype).eps ** 2) * scale.clamp_min(torch.finfo(mean.dtype).tiny)
    return m, var.clamp_min(tiny).sqrt()


def step_marginals(source, T: int | None = None) -> tuple[Tensor, Tensor]:  # noqa: N803
    """Per-step position marginals of a ProMP or a trajectory Gaussian.

    Args:
        source: a `ProMP` (needs T; phases linspace(0, 1, T)), a `TrajectoryGaussian` with
            mean (T, D), or a tuple (mean (T, D), cov (T, D, D)) of marginal moments.
        T: number of steps for a ProMP; checked against the others if given.
    Returns:
        mean (T, D) [world units], cov (T, D, D) [world units^2] (sigma_y included).
    """
    if isinstance(source, ProMP):
        if isinstance(T, bool) or not isinstance(T, int) or T < 1:
            raise UserInputError(f"T={T!r} must be a positive int (the number of steps)")
        dist = trajectory_gaussian(source, T)
        mean, full = dist.mean, dist.covariance
    elif isinstance(source, TrajectoryGaussian):
        if source.batch_shape != ():
            raise UserInputError(
                f"collision_probability takes one trajectory Gaussian, got batch shape "
                f"{tuple(source.batch_shape)}"
            )
        mean, full = source.mean, source.covariance
    elif isinstance(source, (tuple, list)) and len(source) == 2:
        mean, cov = (torch.as_tensor(v) for v in source)
        if mean.dim() != 2 or cov.shape != (*mean.shape, mean.shape[-1]):
            raise UserInputError(
                f"moments must be (mean (T, D), cov (T, D, D)), got shapes {tuple(mean.shape)} "
                f"and {tuple(cov.shape)}"
            )
        full = None
    else:
        raise UserInputError(
            "collision_probability takes a ProMP, a TrajectoryGaussian or a tuple (mean (T, D), "
            f"cov (T, D, D)), got {type(source).__name__}"
        )
    if full is not None:
        Tm, D = mean.shape  # noqa: N806
        blocks = torch.diagonal(full.reshape(Tm, D, Tm, D), dim1=0, dim2=2)  # (D, D, T)
        cov = blocks.permute(2, 0, 1)
    if T is not None and mean.shape[0] != T:
        raise UserInputError(f"T={T} does not match the {mean.shape[0]} steps of the moments")
    return mean, cov


def collision_probability(
    source,
    sdf: SDF,
    T: int | None = None,  # noqa: N803
    safety_radius: float = 0.0,
    kappa: float | None = None,
) -> Tensor:
    """Unscented estimate of P(sdf(x_t) - r <= 0) at every step (module docstring).

    Args:
        source: a `ProMP` (with T), a `TrajectoryGaussian` (mean (T, D)) or a tuple
            (mean (T, D), cov (T, D, D)) of per-step position moments [world units].
        sdf: (..., D) -> (...) signed distance, positive outside obstacles [world units].
        T: number of steps (phases linspace(0, 1, T)); required for a ProMP.
        safety_radius: r [world units].
        kappa: unscented spread, None: max(3 - D, 0).
    Returns:
        (T,) probabilities Phi(-m_t / sigma_t).
    """
    _check_sdf(sdf)
    r = _check_radius(safety_radius)
    mean, cov = step_marginals(source, T)
    m, s = unscented_distance_moments(mean, cov, sdf, kappa, r)
    return torch.special.ndtr(-m / s)


# ------------------------------------------------------------------------ KL
def weight_kl(mu: Tensor, chol: Tensor, mu0: Tensor, chol0: Tensor) -> Tensor:
    """KL(N(mu, L L^T) || N(mu0, L0 L0^T)) [nats] from lower Cholesky factors.

    Args:
        mu, mu0: (M,) means; chol, chol0: (M, M) lower-triangular factors, positive diagonal.
    """
    a = torch.linalg.solve_triangular(chol0, chol, upper=False)  # L0^-1 L
    b = torch.linalg.solve_triangular(chol0, (mu - mu0)[:, None], upper=False)
    logdet = torch.log(chol0.diagonal()).sum() - torch.log(chol.diagonal()).sum()
    return 0.5 * (a.square().sum() + b.square().sum() - mu.shape[0]) + logdet


def _whitened_kl(a: Tensor, c_low: Tensor, c_log: Tensor) -> Tensor:
    """KL of mu = mu0 + L0 a, chol = L0 C against N(mu0, L0 L0^T), C = tril(c_low,-1)+diag(e^c)."""
    off = torch.tril(c_low, -1)
    frob = off.square().sum() + torch.exp(2.0 * c_log).sum()
    return 0.5 * (frob + a.square().sum() - a.shape[0]) - c_log.sum()


# ---------------------------------------------------------------- algorithm
def _lbfgs(params: list[Tensor], loss_fn: Callable[[], Tensor], config: CPMPConfig) -> int:
    """Minimise loss_fn over params with L-BFGS (strong Wolfe); returns the iterations taken.

    A fresh optimiser per outer iteration: its curvature memory belongs to the previous
    multipliers' objective.
    """
    dtype = params[0].dtype
    opt = torch.optim.LBFGS(
        params,
        lr=1.0,
        max_iter=config.inner_iterations,
        history_size=config.history_size,
        tolerance_grad=max(1e-7, 10.0 * torch.finfo(dtype).eps),
        tolerance_change=1e-12 if dtype == torch.float64 else 1e-9,
        line_search_fn="strong_wolfe",
    )

    def closure() -> Tensor:
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        return loss

    opt.step(closure)
    return int(opt.state[params[0]].get("n_iter", 0))


def fit_demos_promp(demos: Tensor, config: CPMPConfig | None = None) -> ProMP:
    """d_w, the demos' ProMP that `constrained_promp` adapts (and starts from).

    Args:
        demos: (K, T, D) time-normalised demonstrations [world units], K >= 2.
        config: read: n_basis, width, ridge, sigma_w_reg (default `CPMPConfig()`).
    """
    config = CPMPConfig() if config is None else config
    validate(config)
    demos = _check_demos(demos)
    basis = GaussianBasis(config.n_basis or demos.shape[1], width=config.width)
    return ProMP.fit(demos, basis, ridge=config.ridge, sigma_w_reg=config.sigma_w_reg)


def constrained_promp(
    demos: Tensor,
    sdf: SDF,
    config: CPMPConfig | None = None,
    safety_radius: float = 0.0,
    callback: Callback | None = None,
    progress: bool = False,
) -> CPMPResult:
    """Adapt the demos' ProMP to an obstacle scene with CPMP (module docstring).

    Args:
        demos: (K, T, D) time-normalised demonstrations [world units], K >= 2; sets dtype
            and device (a non-float input becomes float64).
        sdf: (..., D) points -> (...) signed distance, positive outside obstacles, differentiable
            [world units] (e.g. a `GridSDF` or `Scene.analytic_sdf`).
        config: parameters (default `CPMPConfig()`).
        safety_radius: r [world units]; the constraint is P(sdf(x_t) - r <= 0) <= alpha.
        callback: called after every outer iteration with (iteration (0-based), that
            iteration's entries of the history (float per key), q at the T steps as a
            `TrajectoryGaussian`); for monitoring only, it cannot change the solve.
        progress: show a progress bar over the outer iterations.
    Returns:
        `CPMPResult`.
    Raises:
        UserInputError: bad demos, config, sdf or safety radius; an sdf returning the wrong
            shape or NaN.
    """
    config = CPMPConfig() if config is None else config
    validate(config)
    demos = _check_demos(demos)
    _check_sdf(sdf)
    r = _check_radius(safety_radius)
    start_time = time.perf_counter()
    K, T, D = demos.shape  # noqa: N806
    dtype, device = demos.dtype, demos.device

    d_w = fit_demos_promp(demos, config)
    basis = d_w.basis
    M = d_w.n_weights  # noqa: N806
    chol0 = _factor(d_w.sigma_w, "the demos' weight covariance Sigma_w0")
    z = linear_phase(T, dtype=dtype, device=device)
    psi = d_w.basis_matrix(z)  # (T*D, M) time-major rows
    mean0 = (psi @ d_w.mu_w).reshape(T, D)
    g_mat = (psi @ chol0).reshape(T, D, M)  # Phi_t L0
    noise = torch.diag(d_w.sigma_y)  # (D, D)
    ell = float((g_mat.square().sum(-1) + d_w.sigma_y).mean().sqrt())
    ell = ell if math.isfinite(ell) and ell > 0 else 1.0
    z_a = _z_alpha(config.alpha)
    kappa = config.kappa

    a = torch.zeros(M, dtype=dtype, device=device, requires_grad=True)
    c_low = torch.zeros(M, M, dtype=dtype, device=device, requires_grad=True)
    c_log = torch.zeros(M, dtype=dtype, device=device, requires_grad=True)
    params = [a, c_low, c_log]

    def factor_c() -> Tensor:
        return torch.tril(c_low, -1) + torch.diag(torch.exp(c_log))

    def adapted() -> ProMP:
        """q_w at the current parameters (detached)."""
        with torch.no_grad():
            chol = chol0 @ factor_c()
            mu_w = d_w.mu_w + chol0 @ a
            sigma_w = chol @ chol.T
            sigma_w = 0.5 * (sigma_w + sigma_w.T)
        return ProMP(basis, mu_w.detach().clone(), sigma_w.detach().clone(), d_w.sigma_y, D)

    def moments() -> tuple[Tensor, Tensor]:
        """(T,) unscented m_t and sigma_t of the current q."""
        gc = g_mat @ factor_c()  # (T, D, M)
        cov = gc @ gc.mT + noise  # (T, D, D)
        mean = mean0 + g_mat @ a  # (T, D)
        return unscented_distance_moments(mean, cov, sdf, kappa, r)

    def constraints() -> tuple[Tensor, Tensor, Tensor]:
        m, s = moments()
        return (z_a * s - m) / ell, m, s  # g (T,) unit free, <= 0 when satisfied

    def augmented_lagrangian(lam: Tensor, rho: float) -> Tensor:
        """PHR: KL + 1/(2 rho) sum_t (max(0, lam_t + rho g_t)^2 - lam_t^2)."""
        g, _, _ = constraints()
        h = torch.clamp(lam + rho * g, min=0.0)
        return _whitened_kl(a, c_low, c_log) + (h.square() - lam.square()).sum() / (2.0 * rho)

    lam = torch.zeros(T, dtype=dtype, device=device)
    rho = float(config.rho)

    hist: dict[str, list[float]] = {
        k: []
        for k in (
            "kl",
            "max_violation",
            "max_probability",
            "rho",
            "multiplier_max",
            "inner_iterations",
        )
    }
    with torch.no_grad():
        g, _, _ = constraints()
    prev_viol = float(g.clamp_min(0).max())
    prev_kl = 0.0  # the start is d_w itself
    status = "max_iterations"
    it = 0  # outer iterations done
    callback_seconds = 0.0
    bar = tqdm(
        range(config.outer_iterations), disable=None if progress else True, desc="CPMP", leave=False
    )
    for _ in bar:
        it += 1
        inner = _lbfgs(params, lambda lam=lam, rho=rho: augmented_lagrangian(lam, rho), config)

        with torch.no_grad():
            g, m, s = constraints()
            kl = float(_whitened_kl(a, c_low, c_log))
            viol = float(g.clamp_min(0).max())
            lam = torch.clamp(lam + rho * g, min=0.0)
            p_max = float(torch.special.ndtr(-m / s).max())
        hist["kl"].append(kl)
        hist["max_violation"].append(viol * ell)
        hist["max_probability"].append(p_max)
        hist["rho"].append(rho)
        hist["multiplier_max"].append(float(lam.max()))
        hist["inner_iterations"].append(float(inner))
        if progress:
            bar.set_postfix(kl=f"{kl:.3g}", p_max=f"{p_max:.2g}")
        if callback is not None:
            callback_start = time.perf_counter()
            q_t = trajectory_gaussian(adapted(), T)
            callback(it - 1, {k: v[-1] for k, v in hist.items()}, q_t)
            callback_seconds += time.perf_counter() - callback_start

        feasible = viol <= config.tol
        if feasible and abs(kl - prev_kl) <= config.kl_tol * max(1.0, abs(kl)):
            status = "converged"
            break
        if not feasible and rho >= config.rho_max:
            status = "infeasible"
            break
        if viol > 0.25 * prev_viol:
            rho = min(rho * config.rho_growth, config.rho_max)
        prev_viol, prev_kl = viol, kl
    bar.close()
    if status == "max_iterations" and viol > config.tol:
        status = "infeasible"

    q_w = adapted()
    with torch.no_grad():
        g, m, s = constraints()
        kl = float(_whitened_kl(a, c_low, c_log))
        margins = (m - z_a * s).detach()
        probabilities = torch.special.ndtr(-m / s).detach()
    return CPMPResult(
        promp=q_w,
        demos_promp=d_w,
        distribution=trajectory_gaussian(q_w, T),
        kl=kl,
        probabilities=probabilities,
        margins=margins,
        max_violation=float((-margins).clamp_min(0).max()),
        multipliers=lam.detach(),
        history={k: torch.tensor(v, dtype=torch.float64) for k, v in hist.items()},
        iterations=it,
        seconds=time.perf_counter() - start_time - callback_seconds,
        status=status,
        config=config,
    )
