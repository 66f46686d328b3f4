"""Evaluation metrics of an optimised trajectory distribution (the keys of metrics.json).

Definitions (q = final distribution, d = demonstration distribution, eps = eps_dist of seed
eq. 3.2, S = window size in points):

- ``collision_free_rate``: fraction of `n_samples` trajectories drawn from q whose every
  point has SDF > 0.
- ``safety_free_rate``: the same with SDF > eps.
- ``kl_to_demos``: KL(q || d) over the whole trajectory [nats] (seed eq. 2.3);
  ``kl_to_demos_initial``: KL(initial policy || d).
- ``mean_max_deviation``: max_t ||mu_q(t) - mu_d(t)|| [demo units].
- ``variance_ratio_far``: mean over DoFs and over the "far" time steps of
  sigma^2_q(t) / sigma^2_d(t). A step t is *near* an obstacle when the **demo mean** is
  within eps of it, sdf(mu_d(t)) <= eps (the demo mean, not q, so that the set of steps
  compared does not depend on the result). t is *far* when |t - s| > 2 S for every near
  step s; without any near step every step is far. null when no step is far.
- ``jerk_ratio``: mean squared third difference along time of `n_samples` samples of q over
  the same for `n_samples` samples of d (null for T < 4).
- ``optimize_seconds``, ``iterations``, ``converged``, ``status``, ``merge_repaired``:
  copied from the optimisation result.
- ``warnings``: a list of strings; every value that would be NaN or inf is written as null
  with an entry here, so the file never holds NaN.

`obstacle_cost` is the per-iteration ``cost/obstacle`` of TensorBoard: the seed's eq. 3.2
cost sum_t max(eps - sdf(x_t), 0) [world units x steps], unscaled, averaged over samples.

Conditioned ProMPs (``metrics.json["conditioned"]["box_<i>"]``, tasks with goals; seed
chapter 4, `conditioned_metrics`), for the optimised distribution's ProMP conditioned on
goal g at phase z_g (promp/pipeline.py), p_g, and the demonstrations' ProMP conditioned on
the same goal, d_g, both as trajectory Gaussians at the T steps (eq. 2.15, with sigma_y):

- ``collision_free_rate`` / ``safety_free_rate``: as above, over `n_samples` samples of p_g.
- ``goal_error``: ||mean of p_g at z_g - g|| [world units].
- ``kl_to_demos``: KL(p_g || d_g) [nats]: how far the obstacles moved the motion to g from
  what the demonstrations alone would do for g (0 without obstacles, up to the optimiser's
  and the projection's error).
- ``end_std``: sqrt of the trace of p_g's covariance at z_g [world units], the remaining
  spread at the goal.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.distributions.gaussian import TrajectoryGaussian

__all__ = [
    "CONDITIONED_KEYS",
    "METRIC_KEYS",
    "compute_metrics",
    "conditioned_metrics",
    "far_steps",
    "mean_squared_jerk",
    "obstacle_cost",
]

METRIC_KEYS = (
    "collision_free_rate",
    "safety_free_rate",
    "kl_to_demos",
    "kl_to_demos_initial",
    "mean_max_deviation",
    "variance_ratio_far",
    "jerk_ratio",
    "optimize_seconds",
    "iterations",
    "converged",
    "status",
    "merge_repaired",
    "warnings",
)

CONDITIONED_KEYS = (
    "collision_free_rate",
    "safety_free_rate",
    "goal_error",
    "kl_to_demos",
    "end_std",
)


def far_steps(near: Tensor, window_size: int) -> Tensor:
    """Time steps more than two window lengths away from every near step.

    Args:
        near: (T,) bool, True where the step counts as near an obstacle.
        window_size: S [time steps].
    Returns:
        (T,) bool; all True when no step is near.
    """
    T = near.shape[0]  # noqa: N806
    t = torch.arange(T, device=near.device)
    s = t[near]
    if s.numel() == 0:
        return torch.ones(T, dtype=torch.bool, device=near.device)
    dist = (t[:, None] - s[None, :]).abs().amin(-1)  # (T,) steps to the closest near step
    return dist > 2 * window_size


def mean_squared_jerk(x: Tensor) -> Tensor:
    """Mean squared third difference along time.

    Args:
        x: (N, T, D) trajectories [units], T >= 4.
    Returns:
        () [units^2 / step^6], averaged over samples, T-3 differences and DoFs.
    """
    j = x[:, 3:] - 3 * x[:, 2:-1] + 3 * x[:, 1:-2] - x[:, :-3]  # (N, T-3, D)
    return j.square().mean()


def obstacle_cost(
    samples: Tensor,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    T: int | None = None,  # noqa: N803
) -> float:
    """Mean eq.-3.2 cost of a batch of samples, sum_t max(eps - sdf(x_t), 0).

    Args:
        samples: (N, T, D) whole trajectories, or (W, N, S, D) window samples of
            independently optimised windows [world units].
        sdf: signed distance, (..., D) -> (...) [world units].
        safety_radius: eps [world units].
        T: trajectory length, needed for window samples.
    Returns:
        mean over samples of the whole-trajectory cost [world units]. For window samples:
        the sum over windows of the mean window cost times T / (W * S) (each step is
        counted about W * S / T times by the windows), the convention of reward/mean.
    """
    with torch.no_grad():
        c = (safety_radius - sdf(samples)).clamp(min=0).sum(-1)  # (N,) or (W, N)
        if samples.dim() == 4:
            if T is None:
                raise ValueError("obstacle_cost of window samples (W, N, S, D) needs T")
            W, _, S, _ = samples.shape  # noqa: N806
            return float(c.mean(1).sum() * T / (W * S))
        return float(c.mean())


def _finite_or_none(name: str, value, warnings: list[str]):
    if value is None:
        return None
    v = float(value)
    if not math.isfinite(v):
        warnings.append(f"{name} is {v}; written as null")
        return None
    return v


def compute_metrics(
    final: TrajectoryGaussian,
    demos: TrajectoryGaussian,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    window_size: int,
    result,
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
) -> dict:
    """All metrics of the module docstring as a JSON-ready dict (no NaN, plain types).

    Args:
        final: q, mean (T, D), covariance (T*D, T*D).
        demos: d, same shapes.
        sdf: signed distance, (..., D) points [units] -> (...) [units].
        safety_radius: eps [units].
        window_size: S [time steps], the resolved window length.
        result: the `OptimizationResult` (read: initial, seconds, iterations, status,
            merge.repaired); anything with these attributes.
        generator: randomness of the samples (q first, then d).
        n_samples: samples drawn from q and from d.
    """
    warns: list[str] = []
    out: dict = {}
    with torch.no_grad():
        x = final.sample(n_samples, generator)  # (n, T, D)
        out["collision_free_rate"] = float(collision_free(x, sdf, 0.0).double().mean())
        out["safety_free_rate"] = float(
            collision_free(x, sdf, float(safety_radius)).double().mean()
        )
        out["kl_to_demos"] = final.kl(demos)
        out["kl_to_demos_initial"] = result.initial.kl(demos)
        out["mean_max_deviation"] = (final.mean - demos.mean).norm(dim=-1).amax()

        near = sdf(demos.mean) <= safety_radius  # (T,)
        far = far_steps(near, int(window_size))
        if bool(far.any()):
            ratio = final.variance / demos.variance  # (T, D)
            out["variance_ratio_far"] = ratio[far].mean()
        else:
            out["variance_ratio_far"] = None
            warns.append(
                f"variance_ratio_far is null: no time step is more than 2 x {window_size} "
                "steps away from the steps where the demo mean is within safety_radius"
            )

        if final.T >= 4:
            y = demos.sample(n_samples, generator)
            out["jerk_ratio"] = mean_squared_jerk(x) / mean_squared_jerk(y)
        else:
            out["jerk_ratio"] = None
            warns.append(f"jerk_ratio is null: T={final.T} < 4 has no third difference")

    for key in (
        "collision_free_rate",
        "safety_free_rate",
        "kl_to_demos",
        "kl_to_demos_initial",
        "mean_max_deviation",
        "variance_ratio_far",
        "jerk_ratio",
    ):
        out[key] = _finite_or_none(key, out[key], warns)
    out["optimize_seconds"] = _finite_or_none("optimize_seconds", result.seconds, warns)
    out["iterations"] = int(result.iterations)
    out["status"] = str(result.status)
    out["converged"] = out["status"] == "converged"
    out["merge_repaired"] = bool(result.merge.repaired)
    out["warnings"] = warns
    return {k: out[k] for k in METRIC_KEYS}


def conditioned_metrics(
    conditioned,
    reference,
    goal: Tensor,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    T: int,  # noqa: N803
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
    phase: float = 1.0,
) -> dict:
    """Metrics of one conditioned ProMP (module docstring), JSON-ready.

    Args:
        conditioned: p_g, the optimised ProMP conditioned on `goal` (a `ProMP`).
        reference: d_g, the demonstrations' ProMP conditioned on the same goal, or None
            (then ``kl_to_demos`` is null).
        goal: (D,) goal [world units].
        sdf: signed distance, (..., D) points [units] -> (...) [units].
        safety_radius: eps [units].
        T: time steps at which p_g is evaluated (phases linspace(0, 1, T)).
        generator: randomness of the samples.
        n_samples: samples drawn from p_g.
        phase: phase at which the goal was observed.
    """
    from torch_demoopt.promp.pipeline import trajectory_gaussian

    warns: list[str] = []
    with torch.no_grad():
        p = trajectory_gaussian(conditioned, T)
        x = p.sample(n_samples, generator)  # (n, T, D)
        z = torch.tensor([float(phase)], dtype=conditioned.dtype, device=conditioned.device)
        mean_g, var_g = conditioned.marginals(z)  # (1, D) each
        g = torch.as_tensor(goal, dtype=mean_g.dtype, device=mean_g.device)
        out = {
            "collision_free_rate": collision_free(x, sdf, 0.0).double().mean(),
            "safety_free_rate": collision_free(x, sdf, float(safety_radius)).double().mean(),
            "goal_error": (mean_g[0] - g).norm(),
            "kl_to_demos": None if reference is None else p.kl(trajectory_gaussian(reference, T)),
            "end_std": var_g[0].sum().sqrt(),
        }
    res = {k: _finite_or_none(k, out[k], warns) for k in CONDITIONED_KEYS}
    if warns:
        res["warnings"] = warns
    return res
