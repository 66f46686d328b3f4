"""The seed's problem 3.3 solved in a family of smooth deformations of d (policy=deformation).

The seed's per-iteration problem (eq. 3.3) is

    maximise E_p[R] - B KL(p || d)   subject to   KL(p || q) <= epsilon.

The seed solves it over *all* distributions (eq. 3.7, p ∝ exp(R / (B + eta)) d^a q^(1-a))
and then fits a Gaussian to the weighted samples by ML (eqs. 3.21-3.23). That fit is a
moment match (an M-projection): it covers the mass of the weighted samples, so when they
pass on both sides of an obstacle, or reach just past its margin, part of the fitted
mass stays inside (measured: docs/design-notes.md, "The deformation family").

Here p is searched *inside* a family whose members look like the demonstrations by
construction, and problem 3.3 is solved there directly:

    x = mu_D + delta(t) + a(t) * (x_d - mu_D),   x_d ~ d,

with delta(t) = sigma_D sum_j phi_j(t) b_j, a mean shift (b in units of the demos' spread
sigma_D per DoF, so runs in mm and in m are the same), and
log a(t) = sum_j phi_j(t) min(c_j, 0), a per-DoF scale (<= 1) of the demos' own deviations.
Each member is the push-forward of d by a smooth affine map, so its samples are the
demos' samples bent smoothly: their correlations are d's, their jerk is d's up to the
smooth fields, and wherever delta = 0 and a = 1 the marginals are d's exactly.
theta = (b, c) has shape (2, J, D); theta = 0 is d itself, and the run starts there (no
obstacle: d is returned exactly). a <= 1 means the deformation may narrow the demos'
spread, never widen it: a wider spread is never what clears an obstacle, and without the
bound the first updates of a run whose obstacle sits on the demo mean widen it on both
sides instead of choosing one (measured, same section).

**Windows are groups of basis functions.** phi_j(t) = (1 - s^2)^4 for |s| < 1,
s = (t - t_j) / (sqrt(8) h): bumps of the shape of a Gaussian of std h, three times
differentiable and exactly zero beyond their radius, spaced h = max(1, (S - 1) / 4) steps
apart for window size S. An iteration optimises only the bumps whose centre lies within
(S - 1) / 2 steps of a penalised step (and those an earlier iteration moved): the
deformation is local to a window around each obstacle encounter, S sets how local, as in
the seed (Figs. 3.11, 3.16), and steps outside the moved bumps keep d's distribution.
``window.stride`` does not apply.

**The update.** In the family, KL(q_theta || q_theta') and KL(q_theta || d) have closed
forms (`SmoothDeformation.kl`), and E_q[R] is estimated from rollouts reparameterised
through the family (x_i = mu + delta + a u_i with u_i ~ d - mu_D drawn once per iteration,
so the estimate is a smooth function of theta with exact gradients through the reward).
Each iteration evaluates ``rollouts`` of them and fits a stratified subset (`_strata`):
the rollouts with a penalty and those without, at most N = ``samples`` of each, weighted
so that the estimate stays unbiased; a tail of a few percent that still collides is then
fitted with up to N rollouts of its own, not a few percent of N (measured on multi-modal
demos: docs/design-notes.md). The Lagrangian of problem 3.3 in the family,

    L(theta) = sum_i w_i R(x_i(theta)) - B KL(q_theta || d) - eta KL(q_theta || q),

is maximised by L-BFGS over the free bumps. eta is the multiplier of the bound, as in the
seed's dual; it is adapted between iterations (doubled when the bound had to be enforced,
halved when a step used less than a quarter of it), and the bound itself is enforced
exactly by shortening the step in theta until KL(q_new || q) <= epsilon * max(1, n / S):
epsilon per window, as in the seed, for the n / S windows the n moved steps span.
Maximising inside the family is mode-seeking (an I-projection): the result passes an
obstacle on one side, without the side choice the weighted ML fit needs
(optim/coupling.py). Each iterate fits its own rollouts; the result is the average of the
last ``patience`` iterates (Polyak-Ruppert averaging), and a run has converged when that
average no longer beats the one a block earlier on common rollouts (`_settled`), or
reward and KL change by less than ``tol``.

The reward must be differentiable with torch autograd (the obstacle rewards of costs/
are) and pointwise in time: inside an update it is called on the steps the free bumps
move only, (R', T', D). A reward that needs whole trajectories (one that knows absolute
time, as the joint-space goal term) carries an attribute ``pointwise = False``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import torch
from torch import Tensor
from tqdm.auto import tqdm

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.history import HISTORY_TAGS, check_reward, converged, record_iteration

__all__ = ["SmoothDeformation", "optimize_deformation"]

# inner L-BFGS steps per update: 5, one more per 20 free parameters beyond 100, at most 10.
# Each iterate fits its own rollouts and the run averages the iterates, so an inner solve
# need not converge: 5 steps beat 10 on the robustness scenes (30-70 free parameters) and
# take half the time, while the KUKA's 210 parameters need 10 (its joint jerk ratio rises
# from 1.7-1.8 to 1.9-2.4 at 5; docs/design-notes.md, "Five inner L-BFGS steps")
_LBFGS_STEPS = (5, 10)
_LBFGS_PARAMETERS_PER_STEP = 20
# converged when a block of `patience` iterations adds less than this fraction of the
# objective gained since d (the KUKA's goal term otherwise inches on for 100 iterations);
# 1 % stopped runs on multi-modal demos while a tail of 5 % still left the obstacle
# (docs/design-notes.md, "Fewer, better-spent reward evaluations")
_PROGRESS = 0.002
_ETA_MIN = 1e-3  # below this (relative to B, floor 1e-3) eta is taken as 0


class SmoothDeformation:
    """The family x = mu_D + delta + a * (x_d - mu_D) over d, for window size S.

    Args:
        demos: d, mean (T, D), covariance (T*D, T*D) (time-major flattening).
        window_size: S [steps] >= 2; sets the bumps' spacing and width (module docstring).
    Attributes:
        phi: (T, J) the bumps; centres: (J,) [steps]; reach: steps from a penalised step
        within which a bump's centre is optimised.
    """

    def __init__(self, demos: TrajectoryGaussian, window_size: int):
        self.demos = demos
        T, D = demos.T, demos.D  # noqa: N806
        dtype, device = demos.mean.dtype, demos.mean.device
        spacing = max(1.0, (window_size - 1) / 4.0)
        J = max(2, int(math.ceil((T - 1) / spacing)) + 1)  # noqa: N806
        self.centres = torch.linspace(0.0, T - 1, J, dtype=dtype, device=device)
        width = (T - 1) / (J - 1)
        t = torch.arange(T, dtype=dtype, device=device)
        # (1 - s^2)^4 on |s| < 1: the shape of a Gaussian of std `width` (1 - s^2 ~ e^-s^2
        # for small s, so radius sqrt(8) width), three times differentiable, and exactly zero
        # beyond its radius, so steps outside every moved bump keep d's distribution exactly
        s = (t[:, None] - self.centres[None]) / (math.sqrt(8.0) * width)
        self.phi = (1.0 - s.square()).clamp_min(0.0).pow(4)
        self.reach = (window_size - 1) / 2.0
        # b is in units of the demos' spread per DoF (std averaged over time), so theta and
        # everything the inner solver sees are unit-free: mm and m give the same run
        self.unit = demos.variance.mean(0).sqrt()  # (D,)
        self.mu = demos.flat_mean  # (M,)
        self.chol = demos.scale_tril  # (M, M)
        self.precision = torch.cholesky_inverse(self.chol)
        # tr(Sigma_2^-1 Sigma_1) for diagonal scalings r: r^T (P o Sigma) r
        self._trace = self.precision * demos.covariance
        self.T, self.D, self.J = T, D, J

    def zeros(self) -> Tensor:
        """(2, J, D) the parameters of d itself."""
        return self.mu.new_zeros(2, self.J, self.D)

    def fields(self, theta: Tensor) -> tuple[Tensor, Tensor]:
        """(2, J, D) theta -> delta (M,) mean shift [demo units], log a (M,) log scales."""
        delta = (self.phi @ theta[0] * self.unit).reshape(-1)
        log_a = (self.phi @ theta[1].clamp(max=0.0)).reshape(-1)  # a <= 1: never wider
        return delta, log_a

    def apply(self, theta: Tensor, u: Tensor) -> Tensor:
        """(N, M) deviations u = x_d - mu_D of samples of d -> (N, T, D) samples of q_theta."""
        delta, log_a = self.fields(theta)
        return (self.mu + delta + log_a.exp() * u).reshape(-1, self.T, self.D)

    def sample_deviations(self, n: int, generator: torch.Generator | None) -> Tensor:
        """(n, M) x_d - mu_D for n samples x_d of d."""
        # drawn in single precision (5x faster than double on CPU; rollouts need no more)
        z = torch.randn(
            n, self.mu.numel(), generator=generator, dtype=torch.float32, device=self.mu.device
        )
        return z.to(self.mu.dtype) @ self.chol.T

    def kl(self, theta1: Tensor, theta2: Tensor | None = None) -> Tensor:
        """KL(q_theta1 || q_theta2) [nats], closed form; theta2=None: KL(q_theta1 || d)."""
        return self.kl_fields(self.fields(theta1), None if theta2 is None else self.fields(theta2))

    def kl_fields(
        self, fields1: tuple[Tensor, Tensor], fields2: tuple[Tensor, Tensor] | None = None
    ) -> Tensor:
        """`kl` from the members' fields (delta, log a), each (M,); None: d itself."""
        d1, l1 = fields1
        r = l1.exp()
        shift = d1
        if fields2 is not None:
            d2, l2 = fields2
            r = r * (-l2).exp()
            shift = (d1 - d2) * (-l2).exp()
            l1 = l1 - l2
        M = r.numel()  # noqa: N806
        quad = shift @ (self.precision @ shift)
        return 0.5 * (r @ (self._trace @ r) - M + quad) - l1.sum()

    def gaussian(self, theta: Tensor) -> TrajectoryGaussian:
        """q_theta as a trajectory Gaussian: mean (T, D), covariance a Sigma_D a."""
        delta, log_a = self.fields(theta.detach())
        a = log_a.exp()
        cov = a[:, None] * self.demos.covariance * a[None, :]
        return TrajectoryGaussian.from_flat(self.mu + delta, cov, self.D)

    def support(self, bumps: Tensor) -> Tensor:
        """(J,) bool bumps -> (T,) bool the steps some of them move."""
        return (self.phi[:, bumps] > 0).any(-1)

    def local(self, active_t: Tensor) -> Tensor:
        """(T,) bool penalised steps -> (J,) bool the bumps within reach of one."""
        steps = torch.nonzero(active_t).reshape(-1).to(self.centres)
        if steps.numel() == 0:
            return torch.zeros(self.J, dtype=torch.bool, device=self.centres.device)
        return (self.centres[:, None] - steps[None]).abs().amin(-1) <= self.reach


def _rollouts(
    family: SmoothDeformation,
    theta: Tensor,
    u: Tensor,
    project: Callable[[Tensor], Tensor] | None,
    steps: slice | Tensor = slice(None),
) -> Tensor:
    """(R, M) deviations -> (R, T', D) rollouts of q_theta at `steps`, projected if asked."""
    x = family.apply(theta, u)[:, steps]
    return x if project is None else project(x)


def _strata(r: Tensor, n: int, generator: torch.Generator | None) -> tuple[Tensor, Tensor]:
    """(R, T) rewards of R rollouts -> the rollouts the update fits, (R',) indices, and
    their weights (R',), summing to 1.

    Two strata: the rollouts with a penalty somewhere and those without. Each keeps at
    most n members, drawn uniformly, and each member weighs its stratum's share of the R
    rollouts over the members kept, so sum_i w_i R_i(theta) is an unbiased estimate of
    the mean reward over all R rollouts for every theta (stratified sampling). The
    penalised rollouts carry the reward's gradient, and a rare one (a tail of a few
    percent) is fitted with n rollouts of its own instead of a few percent of n.
    """
    hit = (r != 0).any(-1)
    index, weight = [], []
    for members in (torch.nonzero(hit).reshape(-1), torch.nonzero(~hit).reshape(-1)):
        if members.numel() == 0:
            continue
        if members.numel() > n:
            order = torch.randperm(members.numel(), generator=generator, device="cpu")
            kept = members[order[:n].to(members.device)]
        else:
            kept = members
        index.append(kept)
        share = members.numel() / kept.numel() / r.shape[0]
        weight.append(torch.full((kept.numel(),), share, dtype=r.dtype, device=r.device))
    return torch.cat(index), torch.cat(weight)


def _inner_steps(n: int) -> int:
    """L-BFGS steps of an inner solve over n free parameters (`_LBFGS_STEPS`)."""
    low, high = _LBFGS_STEPS
    return min(high, max(low, math.ceil(n / _LBFGS_PARAMETERS_PER_STEP)))


def _maximise(
    family: SmoothDeformation,
    u: Tensor,
    weight: Tensor,
    reward_fn: Callable[[Tensor], Tensor],
    project: Callable[[Tensor], Tensor] | None,
    theta0: Tensor,
    free: Tensor,
    B: float,  # noqa: N803
    eta: float,
) -> Tensor:
    """argmax over the free entries of theta of the Lagrangian (module docstring)."""
    index = free[None, :, None].expand_as(theta0)
    start = theta0[index].clone()
    if start.numel() == 0:
        return theta0
    v = start.clone().requires_grad_(True)
    opt = torch.optim.LBFGS(
        [v],
        lr=1.0,
        max_iter=_inner_steps(start.numel()),
        tolerance_grad=1e-7,
        tolerance_change=1e-9,
        line_search_fn="strong_wolfe",
    )

    def full(values: Tensor) -> Tensor:
        return theta0.masked_scatter(index, values)

    # a pointwise reward is evaluated where v moves the rollouts only: the other steps'
    # rewards do not depend on v (a reward that needs whole trajectories says so by a
    # `pointwise = False` attribute)
    moving = family.support(free)
    steps = torch.nonzero(moving).reshape(-1)
    if not getattr(reward_fn, "pointwise", True) or bool(moving.all()):
        steps = slice(None)

    # the rollouts at those steps only: x = mu + delta + a u there (`SmoothDeformation.apply`)
    T, D = family.T, family.D  # noqa: N806
    mu_steps = family.mu.reshape(T, D)[steps]
    u_steps = u.reshape(-1, T, D)[:, steps]
    fields0 = family.fields(theta0) if eta > 0 else None

    def closure() -> Tensor:
        opt.zero_grad()
        fields = family.fields(full(v))
        delta, log_a = (f.reshape(T, D)[steps] for f in fields)
        x = mu_steps + delta + log_a.exp() * u_steps
        r = reward_fn(x if project is None else project(x))
        if not r.requires_grad:
            raise UserInputError(
                "optimizer.policy=deformation needs a reward that torch autograd can "
                "differentiate (the obstacle rewards of torch_demoopt.costs are); this "
                "reward_fn returned a tensor without gradient: use optimizer.policy=gaussian"
            )
        loss = -(weight * r.sum(-1)).sum() + B * family.kl_fields(fields)
        if fields0 is not None:
            loss = loss + eta * family.kl_fields(fields, fields0)
        loss.backward()
        return loss

    opt.step(closure)
    return full(v.detach())


def optimize_deformation(
    demos: TrajectoryGaussian,
    reward_fn: Callable[[Tensor], Tensor],
    config,
    window_size: int,
    generator: torch.Generator | None = None,
    callback=None,
    progress: bool = False,
    project: Callable[[Tensor], Tensor] | None = None,
    time_budget: float | None = None,
    stop: Callable[[TrajectoryGaussian], bool] | None = None,
):
    """Optimise q_theta (module docstring); returns (theta, family, history, status, it).
    ``stop(q_theta) -> True`` after an iteration ends the run there with that iterate.

    Called by `optim.optimize.optimize` for ``config.policy == "deformation"``, which
    wraps the result into an `OptimizationResult`.
    """
    start_time = time.perf_counter()
    family = SmoothDeformation(demos, window_size)
    theta = family.zeros()
    moved = torch.zeros(family.J, dtype=torch.bool, device=theta.device)
    B, eps, N = float(config.B), float(config.epsilon), config.samples  # noqa: N806
    rollouts = max(int(config.rollouts), N)
    eta = 1.0
    eta_floor = _ETA_MIN * max(B, 1.0)
    hist: dict[str, list[float]] = {k: [] for k in (*HISTORY_TAGS, "reps/kl_bound")}
    recent: list[Tensor] = []  # the last 2 x `patience` iterates (the last block is averaged)
    best_reward, best_theta = -math.inf, theta
    status, it, longest = "max_iterations", 0, 0.0
    bar = tqdm(
        range(config.iterations), disable=None if progress else True, desc="REPS", leave=False
    )
    for it in bar:
        iteration_start = time.perf_counter()
        u = family.sample_deviations(rollouts, generator)
        with torch.no_grad():
            x = _rollouts(family, theta, u, project)
            r = reward_fn(x)
        check_reward(r, (rollouts, demos.T))
        total_reward = float(r.sum(-1).mean())
        if total_reward >= best_reward:
            best_reward, best_theta = total_reward, theta
        free = family.local((r != 0).any(0)) | moved
        fit, weight = _strata(r, N, generator)
        proposal = _maximise(family, u[fit], weight, reward_fn, project, theta, free, B, eta)
        # epsilon bounds each window's step, as in the seed: the step of a deformation that
        # moves n steps may use the bound of the n / S windows those steps span
        bound = eps * max(1.0, int(family.support(free).sum()) / window_size)
        with torch.no_grad():
            kl_step = float(family.kl(proposal, theta))
            fraction = 1.0
            while kl_step > bound and fraction > 1e-4:  # the bound, enforced exactly
                fraction *= 0.5
                kl_step = float(family.kl(theta + fraction * (proposal - theta), theta))
            new = theta + fraction * (proposal - theta)
            moved = moved | (new != theta).any(0).any(-1)
            theta = new
            kl_d = float(family.kl(theta))
        recent = [*recent[-(2 * config.patience - 1) :], theta]
        if fraction < 1.0:
            eta = max(2.0 * eta, eta_floor)
        elif kl_step < bound / 4:
            eta = eta / 2.0 if eta / 2.0 >= eta_floor else 0.0
        stats = {
            "reward/mean": total_reward,
            "kl/demos": kl_d,
            "reps/eta": eta,
            "reps/ess": float(fit.numel()),  # the rollouts the update fitted
            "reps/kl_step": kl_step,
            "reps/kl_bound": bound,
            "reps/step_fraction": fraction,
            "reward/free_fraction": float((r == 0).all(-1).double().mean()),
        }
        record_iteration(hist, stats, it, x, callback, bar if progress else None)
        if stop is not None and stop(family.gaussian(theta)):
            status = "stopped"
            break
        # tol = 0 means: never converged, run every iteration
        if config.tol > 0 and (
            converged(hist, config.patience, config.tol)
            or _settled(
                family, recent, config.patience, u, reward_fn, project, B, hist["reward/mean"][0]
            )
        ):
            status = "converged"
            break
        if time_budget is not None:
            now = time.perf_counter()
            longest = max(longest, now - iteration_start)
            if now + longest > start_time + time_budget:
                status = "time_budget"
                break
    bar.close()
    if status == "stopped":
        pass  # the caller's criterion holds for this very iterate
    elif max(hist["reward/free_fraction"][-config.patience :]) == 0.0:
        status, theta = "infeasible", best_theta
    elif status == "time_budget":
        theta = best_theta
    else:
        # every iterate fits its own rollouts; their average over the last block is the
        # stochastic-approximation estimate of the optimum (Polyak-Ruppert averaging), with
        # less of one sample set's noise
        theta = torch.stack(recent[-config.patience :]).mean(0)
    return theta, family, hist, status, it + 1


def _settled(
    family: SmoothDeformation,
    iterates: list[Tensor],
    patience: int,
    u: Tensor,
    reward_fn: Callable[[Tensor], Tensor],
    project: Callable[[Tensor], Tensor] | None,
    B: float,  # noqa: N803
    start: float,
) -> bool:
    """The result no longer improves: the average of the last `patience` iterates (what
    the run returns) beats the average one block earlier, in the objective of problem 3.3
    E[R] - B KL(q || d) evaluated on the same rollouts u, by less than _PROGRESS of what
    the objective has gained since d (``start``: the reward of d at iteration 0).

    Common rollouts make the comparison paired: a run still making progress (a tail of
    samples leaving the obstacle, a percent per block) wins it almost surely, a run whose
    iterates only fluctuate around the optimum loses it about half the time. (A margin of
    two standard errors stopped runs on multi-modal demos while their collision-free rate
    still rose from 0.92 to 0.99: docs/design-notes.md, "The deformation family".)
    """
    if patience < 2 or len(iterates) < 2 * patience:
        return False
    before = torch.stack(iterates[:patience]).mean(0)
    recent = torch.stack(iterates[patience:]).mean(0)
    objective = []
    with torch.no_grad():
        for theta in (before, recent):
            reward = float(reward_fn(_rollouts(family, theta, u, project)).sum(-1).mean())
            objective.append(reward - B * float(family.kl(theta)))
    gain = objective[1] - objective[0]
    return gain <= _PROGRESS * max(objective[1] - start, 0.0)
