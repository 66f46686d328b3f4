"""STOMP, the stochastic trajectory optimiser the seed compares against (sections 3.2.1, 3.3.1).

Kalakrishnan et al., "STOMP: Stochastic Trajectory Optimization for Motion Planning"
(ICRA 2011), written from the paper's description. The seed borrows its obstacle cost
(eq. 3.2) and its clipping at joint limits (section 3.4) from it and compares against it in
Figs. 3.9 and 3.15; the comparison setting of Fig. 3.9 (uncorrelated exploration noise) is
``noise="uncorrelated"``.

One trajectory theta of T steps and D DoFs, start theta_0 and goal theta_{T-1} fixed, the
n = T - 2 interior steps free. Per DoF and in units of that DoF's scale s_d (the demos'
standard deviation averaged over time, so that every weight is unit free):

* **Accelerations.** a = A theta + b: the second difference at each of the T steps of the
  trajectory held at its start before step 0 and at its goal after step T-1. A (T, n) is
  the finite-difference matrix, b the (constant) contribution of the fixed end points.
* **Precision.** R = A^T A (n, n); the control cost is 1/2 w ||a||^2 = 1/2 w theta^T R
  theta + linear + const, written per step as c_t = 1/2 w a_t^2.
* **Noise.** eps ~ N(0, c R^{-1}) per DoF (``correlated``: smooth perturbations, zero at the
  fixed end points), c chosen so the largest standard deviation is ``noise_std`` s_d; or
  ``uncorrelated``: N(0, noise_std^2 s_d^2 I) (seed Fig. 3.9).
* **Costs.** Rollout k = theta + eps_k, clipped to the joint limits; per step cost
  q_{k,t} = -reward_fn (the same reward interface as `optimize`) plus c_{k,t}; cost-to-go
  S_{k,i} = sum_{t >= i} (q_{k,t} + c_{k,t}).
* **Weights.** P_{k,i} = exp(-h (S_{k,i} - min_k S_{k,i}) / (max_k S_{k,i} - min_k S_{k,i})),
  normalised over k (uniform when all S_{k,i} are equal).
* **Update.** delta_i = sum_k P_{k,i} eps_{k,i}, then delta <- M delta with M = R^{-1} scaled
  column by column so that each column's largest entry is 1/n (the smoothing projection),
  theta <- theta + step_size delta, clipped to the joint limits.
* **Reuse.** Optionally the ``reuse`` cheapest rollouts of the previous iteration join the
  next iteration's rollouts (as noise relative to the new theta).

Trajectories are ``(N, T, D)``; the noise of the n interior steps is ``(N, n, D)``, each DoF
an independent draw (no flattening across DoFs is needed).
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Optional

import torch
from torch import Tensor
from tqdm.auto import tqdm

from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError, check_integer, check_number

__all__ = [
    "NOISE_KINDS",
    "INITS",
    "StompConfig",
    "StompResult",
    "cost_to_go_probabilities",
    "finite_difference_matrix",
    "noise_covariance",
    "precision_matrix",
    "sample_noise",
    "smoothing_matrix",
    "step_costs",
    "stomp",
    "trajectory_metrics",
]

NOISE_KINDS = ("correlated", "uncorrelated")
INITS = ("demo_mean", "straight_line")

# per-step rewards: trajectories (N, T, D) -> (N, T); the interface of `optimize`
RewardFn = Callable[[Tensor], Tensor]
Callback = Callable[[int, dict, Tensor], None]
SDF = Callable[[Tensor], Tensor]


@dataclass
class StompConfig:
    """Parameters of STOMP (usable as a Hydra schema; names would be `stomp.*`).

    rollouts: K, noisy trajectories per iteration (>= 2).
    iterations: iteration cap.
    noise: "correlated" (N(0, R^{-1}), STOMP) or "uncorrelated" (N(0, I), seed Fig. 3.9).
    noise_std: largest standard deviation of the exploration noise, in units of the demos'
        per-DoF standard deviation averaged over time.
    noise_decay: factor applied to the noise standard deviation after every iteration,
        in (0, 1]; 1 keeps it constant, as in the paper.
    h: sensitivity of the exponentiated, normalised cost-to-go (the paper's h).
    smoothness_weight: w of the control cost 1/2 w theta^T R theta (theta in units of the
        per-DoF scale), >= 0.
    smooth_update: project the update with M; None = only for correlated noise (in the
        uncorrelated comparison setting nothing imposes smoothness).
    step_size: factor on the smoothed update, > 0.
    reuse: the cheapest rollouts of the previous iteration added to the next one, >= 0.
    init: starting trajectory, "demo_mean" or "straight_line" (start to goal of the mean).
    lower, upper: (D,) joint limits [trajectory units], or None for no limit; rollouts and
        updates are clipped to them.
    tol, patience: stop when the mean total cost of the last `patience` iterations differs
        from that of the `patience` before by at most tol x max(|costs|, 1).
    """

    rollouts: int = 20
    iterations: int = 100
    noise: str = "correlated"
    noise_std: float = 1.0
    noise_decay: float = 1.0
    h: float = 10.0
    smoothness_weight: float = 1.0
    smooth_update: Optional[bool] = None  # noqa: UP045 - OmegaConf needs typing.Optional
    step_size: float = 1.0
    reuse: int = 0
    init: str = "demo_mean"
    lower: Optional[list[float]] = None  # noqa: UP045
    upper: Optional[list[float]] = None  # noqa: UP045
    tol: float = 1e-3
    patience: int = 10


@dataclass
class StompResult:
    """What `stomp` returns.

    trajectory: (T, D) the optimised trajectory (the last iterate).
    initial: (T, D) the starting trajectory.
    history: per-iteration tensors (iterations,) of the trajectory after each update:
        "cost/total", "cost/obstacle" (sum_t -reward), "cost/smoothness" (1/2 w ||a||^2),
        "cost/rollouts" (mean total cost of the rollouts), "noise/std" (relative).
    status: "converged" or "max_iterations".
    """

    trajectory: Tensor
    initial: Tensor
    history: dict[str, Tensor]
    iterations: int
    seconds: float
    status: str
    config: StompConfig = field(repr=False, default_factory=StompConfig)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def metrics(self, demos: TrajectoryGaussian, sdf: SDF, margin: float = 0.0) -> dict:
        """`trajectory_metrics` of the result plus seconds, iterations and status."""
        out = trajectory_metrics(self.trajectory, demos, sdf, margin)
        out.update(seconds=float(self.seconds), iterations=int(self.iterations), status=self.status)
        return out


# ------------------------------------------------------------------ matrices
def finite_difference_matrix(
    T: int,
    dtype: torch.dtype = torch.float64,
    device=None,  # noqa: N803
) -> Tensor:
    """A (T, T-2): accelerations at every step as a linear map of the interior steps.

    Row t is the second difference x_{t-1} - 2 x_t + x_{t+1} of the trajectory held at its
    start before step 0 and at its goal after step T-1 (zero velocity at the ends); the
    fixed end points only add a constant, which A leaves out.

    Args:
        T: time steps including the fixed start and goal, >= 3.
    """
    _check_T(T)
    n = T - 2
    a = torch.zeros(T, n, dtype=dtype, device=device)
    j = torch.arange(n, device=device)
    a[j + 1, j] = -2.0  # interior step j+1 of the trajectory is column j
    a[j, j] = 1.0
    a[j + 2, j] = 1.0
    return a


def precision_matrix(T: int, dtype: torch.dtype = torch.float64, device=None) -> Tensor:  # noqa: N803
    """R = A^T A (T-2, T-2): the precision of STOMP's noise and the control cost's matrix."""
    a = finite_difference_matrix(T, torch.float64, device)
    return (a.T @ a).to(dtype)


def noise_covariance(
    T: int,
    kind: str = "correlated",
    dtype: torch.dtype = torch.float64,
    device=None,  # noqa: N803
) -> Tensor:
    """(T-2, T-2) unit noise covariance of the interior steps, largest variance 1.

    "correlated": R^{-1} / max(diag R^{-1}); "uncorrelated": the identity.
    """
    _check_T(T)
    if kind not in NOISE_KINDS:
        raise UserInputError(f"stomp noise={kind!r} is unknown; choose one of {list(NOISE_KINDS)}")
    if kind == "uncorrelated":
        return torch.eye(T - 2, dtype=dtype, device=device)
    r_inv = torch.cholesky_inverse(torch.linalg.cholesky(precision_matrix(T, device=device)))
    r_inv = 0.5 * (r_inv + r_inv.T)
    return (r_inv / r_inv.diagonal().max()).to(dtype)


def smoothing_matrix(T: int, dtype: torch.dtype = torch.float64, device=None) -> Tensor:  # noqa: N803
    """M (T-2, T-2): R^{-1} with every column scaled so that its largest entry is 1/(T-2)."""
    r_inv = noise_covariance(T, "correlated", torch.float64, device)
    m = r_inv / (r_inv.amax(0, keepdim=True) * (T - 2))
    return m.to(dtype)


def _noise_factor(T: int, kind: str, dtype, device) -> Tensor:  # noqa: N803
    """F (T-2, T-2) with F F^T = noise_covariance(T, kind)."""
    if kind == "uncorrelated":
        return torch.eye(T - 2, dtype=dtype, device=device)
    # R = L L^T  =>  L^{-T} z has covariance R^{-1}; avoids factorising the ill-conditioned R^{-1}
    r = precision_matrix(T, device=device)
    chol = torch.linalg.cholesky(r)
    eye = torch.eye(T - 2, dtype=torch.float64, device=device)
    f = torch.linalg.solve_triangular(chol.T, eye, upper=True)  # L^{-T}
    f = f / (f.square().sum(1).max().sqrt())  # largest variance 1
    return f.to(dtype)


def sample_noise(
    n: int,
    T: int,  # noqa: N803
    std: Tensor,
    kind: str = "correlated",
    generator: torch.Generator | None = None,
) -> Tensor:
    """Exploration noise of whole trajectories, zero at the fixed start and goal.

    Args:
        n: number of noise trajectories.
        T: time steps including start and goal, >= 3.
        std: (D,) largest standard deviation per DoF [trajectory units]; sets dtype/device.
        kind: "correlated" (covariance proportional to R^{-1}) or "uncorrelated".
        generator: randomness.
    Returns:
        (n, T, D) noise; rows 0 and T-1 are zero.
    """
    _check_T(T)
    if kind not in NOISE_KINDS:
        raise UserInputError(f"stomp noise={kind!r} is unknown; choose one of {list(NOISE_KINDS)}")
    std = torch.as_tensor(std)
    f = _noise_factor(T, kind, std.dtype, std.device)
    z = torch.randn(
        n, T - 2, std.shape[-1], generator=generator, dtype=std.dtype, device=std.device
    )
    eps = torch.einsum("ij,njd->nid", f, z) * std  # (n, T-2, D)
    out = std.new_zeros(n, T, std.shape[-1])
    out[:, 1:-1] = eps
    return out


# --------------------------------------------------------------------- costs
def accelerations(x: Tensor) -> Tensor:
    """(N, T, D) -> (N, T, D) second differences, the trajectory held at its ends (= A x + b)."""
    padded = torch.cat([x[:, :1], x, x[:, -1:]], dim=1)  # (N, T+2, D)
    return padded[:, 2:] - 2 * padded[:, 1:-1] + padded[:, :-2]


def step_costs(
    x: Tensor, reward_fn: RewardFn, scale: Tensor, smoothness_weight: float
) -> tuple[Tensor, Tensor]:
    """Per-step STOMP costs of trajectories.

    Args:
        x: (N, T, D) trajectories [trajectory units].
        reward_fn: (N, T, D) -> (N, T) per-step rewards (<= 0 for costs).
        scale: (D,) per-DoF scale s_d [trajectory units]; accelerations are measured in it.
        smoothness_weight: w [cost units].
    Returns:
        obstacle (N, T) = -reward, smoothness (N, T) = 1/2 w sum_d (a_{t,d} / s_d)^2; their
        sums over t are the state cost and 1/2 w theta^T R theta (+ linear + const).
    """
    r = reward_fn(x)
    if tuple(r.shape) != tuple(x.shape[:2]):
        raise ValueError(
            f"reward_fn must return per-step rewards of shape {tuple(x.shape[:2])}, got "
            f"{tuple(r.shape)}"
        )
    if not bool(torch.isfinite(r).all()):
        raise FloatingPointError("reward_fn returned NaN or inf")
    acc = accelerations(x) / scale
    return -r.to(x.dtype), 0.5 * smoothness_weight * acc.square().sum(-1)


def cost_to_go_probabilities(costs: Tensor, h: float) -> Tensor:
    """STOMP's per-step rollout probabilities.

    Args:
        costs: (K, T) per-step costs of K rollouts.
        h: sensitivity, > 0.
    Returns:
        (K, T) P_{k,i} = exp(-h (S_{k,i} - min_k S) / (max_k S - min_k S)) normalised over k,
        with S_{k,i} = sum_{t >= i} costs_{k,t}; uniform at steps where all S are equal.
    """
    s = costs.flip(-1).cumsum(-1).flip(-1)  # (K, T) cost-to-go
    lo, hi = s.amin(0, keepdim=True), s.amax(0, keepdim=True)
    span = hi - lo
    tiny = torch.finfo(costs.dtype).eps * torch.maximum(hi.abs(), lo.abs()).clamp_min(1.0)
    flat = span <= tiny
    z = torch.where(flat, torch.zeros_like(s), (s - lo) / torch.where(flat, 1.0, span))
    p = torch.exp(-h * z)
    return p / p.sum(0, keepdim=True)


# ------------------------------------------------------------------- metrics
def trajectory_metrics(
    trajectory: Tensor, demos: TrajectoryGaussian, sdf: SDF, margin: float = 0.0
) -> dict:
    """What the comparison reports for one trajectory.

    Args:
        trajectory: (T, D) [trajectory units].
        demos: d, mean (T, D), covariance (T*D, T*D).
        sdf: signed distance, (..., D) -> (...) [trajectory units].
        margin: clearance counted as collision-free [trajectory units].
    Returns:
        dict of floats: demo_log_likelihood (log d(trajectory) [nats]), max_deviation
        (max_t ||x_t - mu_d(t)||), jerk (mean squared third difference [units^2/step^6];
        None for T < 4), collision_free (1.0 if every step has sdf > margin, else 0.0).
    """
    x = trajectory.detach()
    if x.shape != demos.mean.shape:
        raise UserInputError(
            f"trajectory of shape {tuple(x.shape)} does not match the demos' mean "
            f"{tuple(demos.mean.shape)}"
        )
    with torch.no_grad():
        j = x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3]
        return {
            "demo_log_likelihood": float(demos.log_prob(x[None])[0]),
            "max_deviation": float((x - demos.mean).norm(dim=-1).amax()),
            "jerk": float(j.square().mean()) if x.shape[0] >= 4 else None,
            "collision_free": float(collision_free(x[None], sdf, margin)[0]),
        }


# ---------------------------------------------------------------- validation
def _check_T(T) -> None:  # noqa: N802
    if isinstance(T, bool) or not isinstance(T, int) or T < 3:
        raise UserInputError(
            f"STOMP needs a trajectory of T >= 3 time steps (start, goal and at least one free "
            f"step), got T={T!r}"
        )


def validate(config: StompConfig, T: int, D: int) -> None:  # noqa: N803
    """Check every parameter against the problem (T steps, D DoFs); raise UserInputError."""
    _check_T(T)
    check_integer(config.rollouts, "stomp.rollouts", 2)
    check_integer(config.iterations, "stomp.iterations", 1)
    check_integer(config.patience, "stomp.patience", 1)
    check_integer(config.reuse, "stomp.reuse", 0)
    if config.reuse > config.rollouts:
        raise UserInputError(
            f"stomp.reuse={config.reuse} must not exceed stomp.rollouts={config.rollouts}"
        )
    if config.noise not in NOISE_KINDS:
        raise UserInputError(
            f"stomp.noise={config.noise!r} is unknown; choose one of {list(NOISE_KINDS)}"
        )
    if config.init not in INITS:
        raise UserInputError(f"stomp.init={config.init!r} is unknown; choose one of {list(INITS)}")
    if config.smooth_update not in (None, True, False):
        raise UserInputError(f"stomp.smooth_update={config.smooth_update!r} must be a bool or null")
    check_number(config.noise_std, "stomp.noise_std", 0.0, True)
    check_number(config.noise_decay, "stomp.noise_decay", 0.0, True, 1.0)
    check_number(config.h, "stomp.h", 0.0, True)
    check_number(config.smoothness_weight, "stomp.smoothness_weight", 0.0, False)
    check_number(config.step_size, "stomp.step_size", 0.0, True)
    check_number(config.tol, "stomp.tol", 0.0, False)
    for name in ("lower", "upper"):
        lim = getattr(config, name)
        if lim is None:
            continue
        if isinstance(lim, (str, bytes)) or len(lim) != D:
            raise UserInputError(f"stomp.{name}={lim!r} must list one limit per DoF ({D} values)")
        for d, v in enumerate(lim):
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or math.isnan(v):
                raise UserInputError(f"stomp.{name}[{d}]={v!r} must be a number")
    if config.lower is not None and config.upper is not None:
        for d, (lo, hi) in enumerate(zip(config.lower, config.upper, strict=True)):
            if not lo < hi:
                raise UserInputError(
                    f"stomp joint limits of DoF {d}: lower={lo} must be < upper={hi}"
                )


def _limits(config: StompConfig, like: Tensor) -> tuple[Tensor | None, Tensor | None]:
    lo = (
        None
        if config.lower is None
        else torch.as_tensor(config.lower, dtype=like.dtype, device=like.device)
    )
    hi = (
        None
        if config.upper is None
        else torch.as_tensor(config.upper, dtype=like.dtype, device=like.device)
    )
    return lo, hi


def _clip(x: Tensor, lo: Tensor | None, hi: Tensor | None) -> Tensor:
    if lo is None and hi is None:
        return x
    return torch.clamp(x, min=lo, max=hi)


def _converged(costs: list[float], patience: int, tol: float) -> bool:
    if len(costs) < 2 * patience:
        return False
    recent = sum(costs[-patience:]) / patience
    before = sum(costs[-2 * patience : -patience]) / patience
    return abs(recent - before) <= tol * max(abs(recent), abs(before), 1.0)


# ---------------------------------------------------------------- algorithm
def stomp(
    demos: TrajectoryGaussian,
    reward_fn: RewardFn,
    config: StompConfig | None = None,
    generator: torch.Generator | None = None,
    init: Tensor | None = None,
    callback: Callback | None = None,
    progress: bool = False,
) -> StompResult:
    """Optimise one trajectory with STOMP (module docstring), same interface as `optimize`.

    Args:
        demos: d, mean (T, D), covariance (T*D, T*D); gives the start and goal (first and last
            step of the mean), the per-DoF scale s_d = sqrt(mean_t var_d(t)) and the default
            starting trajectory. Only its mean and marginal variances are used.
        reward_fn: (N, T, D) trajectories -> (N, T) per-step rewards (<= 0 for costs).
        config: parameters (default: `StompConfig()`).
        generator: randomness of the rollouts.
        init: (T, D) starting trajectory; overrides `config.init`. Its first and last steps
            are replaced by the demos' start and goal.
        callback: called after every iteration with (iteration, stats, rollouts (K', T, D)).
        progress: show a progress bar.
    Returns:
        `StompResult`.
    Raises:
        UserInputError: bad parameters, joint limits that exclude the start or goal, an
            `init` of the wrong shape or with NaN.
    """
    config = config or StompConfig()
    mean = demos.mean
    if mean.dim() != 2:
        raise UserInputError(
            f"stomp optimises one trajectory: demos must have mean (T, D), got {tuple(mean.shape)}"
        )
    T, D = mean.shape  # noqa: N806
    validate(config, T, D)
    start_time = time.perf_counter()
    dtype, device = mean.dtype, mean.device

    var = demos.variance.mean(0)  # (D,)
    if not bool(torch.isfinite(var).all() and (var > 0).all()):
        raise UserInputError(
            f"the demos' variance per DoF {var.tolist()} must be positive and finite; STOMP "
            "measures its noise and smoothness in it"
        )
    scale = var.sqrt()  # (D,) s_d
    lo, hi = _limits(config, mean)
    ends = mean[[0, -1]]
    if not torch.equal(_clip(ends, lo, hi), ends):
        raise UserInputError(
            f"the start {ends[0].tolist()} or goal {ends[1].tolist()} lies outside the joint "
            f"limits lower={config.lower}, upper={config.upper}; widen the limits"
        )

    if init is not None:
        theta = torch.as_tensor(init, dtype=dtype, device=device).clone()
        if theta.shape != (T, D) or not bool(torch.isfinite(theta).all()):
            raise UserInputError(
                f"stomp init must be a finite (T, D) = ({T}, {D}) trajectory, got shape "
                f"{tuple(theta.shape)}"
            )
    elif config.init == "straight_line":
        s = torch.linspace(0.0, 1.0, T, dtype=dtype, device=device)[:, None]
        theta = (1 - s) * ends[0] + s * ends[1]
    else:
        theta = mean.clone()
    theta[0], theta[-1] = ends[0], ends[1]
    theta = _clip(theta, lo, hi)
    initial = theta.clone()

    smooth = (
        config.smooth_update if config.smooth_update is not None else (config.noise == "correlated")
    )
    factor = _noise_factor(T, config.noise, dtype, device)  # (n, n)
    m = smoothing_matrix(T, dtype, device) if smooth else None
    w = float(config.smoothness_weight)

    hist: dict[str, list[float]] = {
        k: []
        for k in ("cost/total", "cost/obstacle", "cost/smoothness", "cost/rollouts", "noise/std")
    }
    status = "max_iterations"
    reused: Tensor | None = None  # (reuse, T, D) cheapest rollouts of the last iteration
    noise_std = float(config.noise_std)
    it = 0
    bar = tqdm(
        range(config.iterations), disable=None if progress else True, desc="STOMP", leave=False
    )
    for it in bar:
        z = torch.randn(config.rollouts, T - 2, D, generator=generator, dtype=dtype, device=device)
        eps = torch.einsum("ij,kjd->kid", factor, z) * (noise_std * scale)  # (K, n, D)
        x = theta.expand(config.rollouts, T, D).clone()
        x[:, 1:-1] += eps
        if reused is not None:
            x = torch.cat([x, reused], 0)  # (K', T, D)
        x = _clip(x, lo, hi)
        eps = x[:, 1:-1] - theta[1:-1]  # (K', n, D) the noise actually applied

        q, c = step_costs(x, reward_fn, scale, w)  # (K', T) each
        costs = q + c
        p = cost_to_go_probabilities(costs, config.h)[:, 1:-1]  # (K', n)
        delta = (p[..., None] * eps).sum(0)  # (n, D)
        if m is not None:
            delta = m @ delta
        theta = theta.clone()
        theta[1:-1] += config.step_size * delta
        theta = _clip(theta, lo, hi)

        if config.reuse:
            best = costs.sum(-1).argsort()[: config.reuse]
            reused = x[best]

        q0, c0 = step_costs(theta[None], reward_fn, scale, w)
        stats = {
            "cost/total": float(q0.sum() + c0.sum()),
            "cost/obstacle": float(q0.sum()),
            "cost/smoothness": float(c0.sum()),
            "cost/rollouts": float(costs.sum(-1).mean()),
            "noise/std": noise_std,
        }
        for k, v in stats.items():
            hist[k].append(v)
        if callback is not None:
            callback(it, stats, x)
        if progress:
            bar.set_postfix(cost=f"{stats['cost/total']:.3g}")
        noise_std *= config.noise_decay
        if _converged(hist["cost/total"], config.patience, config.tol):
            status = "converged"
            break
    bar.close()

    return StompResult(
        trajectory=theta,
        initial=initial,
        history={k: torch.tensor(v, dtype=torch.float64) for k, v in hist.items()},
        iterations=it + 1,
        seconds=time.perf_counter() - start_time,
        status=status,
        config=config,
    )
