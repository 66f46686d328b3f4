"""The global consensus step of the coupled loop (``window.consensus="global"``).

The coupled loop (`optim.optimize`) solves the modified REPS problem of seed eq. 3.3 in
every sliding window (section 3.1.2) on samples of one global policy q, and re-assembles
the W window updates into q with a consensus step. The default consensus
(``"average"``) is the averaging of seed eq. 3.25, repaired to the nearest positive
definite matrix. This module implements the alternative ``"global"``: no window is
updated on its own; the windows' dual solutions (eqs. 3.17, 3.20) are combined into *one*
update of the global Gaussian. Flattening is time-major (index t*D + d) throughout;
m = S*D is a window's dimension and M = T*D the trajectory's.

Why. With penalty-only rewards (the hinge of eq. 3.2 is exactly zero where nothing is
violated) the REPS weights (3.23) are a truncation to the free rollouts, costing
KL(w || uniform) = -log(free fraction). Once about 14% of the rollouts are free this is
below epsilon = 2, the dual is inactive: eta = 0, a = B / (B + eta) = 1, and every
iteration of every window restarts from d. The fixed point of the loop is then a one-step
Gaussian fit of d truncated to the free set, which leaks mass back into the obstacle. The
averaging consensus still reaches collision-free ~1, but only because averaging the
windows (and the repair of the average) destroys the demonstrations' correlations: on
pick-and-place KL to the demos 2000-3040, jerk ratio 40-60, and KL 18-39 even in windows
far from any obstacle (benchmarks/consensus.md).

The step, for one iteration's samples x (N, T, D) and per-step rewards r (N, T):

1. **Per-window duals**, as in `reps.reps_step`: eta_w minimises the dual (3.17) of
   f = R_w + B log(d_w / q_w), and a_w = B / (B + eta_w).
2. **Trust region towards d.** In a window that sees a penalised step, or a step next to
   one, a_w is capped at ``amax``; the other windows keep their a_w (with eta = 0 they jump
   to the demo chain). The one-step margin: whether the step next to an obstacle
   encounter sees a penalty varies from batch to batch, and without the margin the window
   that ends there jumped towards d in every batch where it did not, put 2-5 % of the
   mass back into the obstacle and kept the collision-free rate oscillating below 0.99
   (2-link letters in joint space, seed 0: 8 of 10 shapes at 0.99 without, 10 with; a
   three-step margin 8, and capping every window starves the exploration).
3. **One global g in information form.** With the Gauss-Markov chain terms of
   `merge.chain_merge`, Lambda_w = Sigma_w^-1 - pad(Sigma_w,seen^-1) and h_w = Lambda_w mu_w
   (the quadratic form of window w's conditional of its new steps given the steps earlier
   windows cover), g has precision and information vector

       Lambda_g = sum_w pad(a_w Lambda_d,w + (1 - a_w) Lambda_q,w),   h_g likewise,

   the chain of the per-window interpolations d_w^a_w q_w^(1 - a_w) of eq. 3.7. Each
   term, and each convex combination of two, is the quadratic form of a proper conditional
   of the window's new steps given its seen ones (semi-definite, definite in the new
   steps), and every step is new in exactly one window: Lambda_g is positive definite for
   any a_w in [0, 1], by construction, with no repair. When all a_w are equal and the
   windows are consistent marginals of Markov Gaussians d and q, g = d^a q^(1-a) exactly.
4. **Active part.** The reward depends on the active steps A only (where some rollout is
   penalised), so p = g(x_rest | x_A) p(x_A), the Rao-Blackwellised update of
   `reps.rb_update`, here on the whole trajectory: per obstacle encounter
   (`coupling.encounters`) p(x_A) is fitted from the coupled weights of the windows that
   overlap it (`coupling.shared_weights`: pooled, one side of the obstacle), with the same
   shrinkage towards g as `rb_update`. Encounters are conditioned on one after the other.
5. **KL guard.** KL(p_w || q_w) <= epsilon in every window, one shared step fraction
   (`reps._kl_guard`). Moment interpolation commutes with taking window marginals, so the
   shortened global step has exactly the shortened windows the guard checked.

Iterations with no penalised rollout at all are not handled here: the loop takes its
exact global step towards the demo chain for both consensus kinds (`optim.optimize`).

**Warm start** (``reoptimize`` of `optimize`): a kept window contributes its *initial*
chain term (Lambda_q0,w, h_q0,w) to every g, so it acts as a boundary condition, as it
does in the averaging; active steps that no re-optimised window covers are not refitted
(their reward did not change); the duals of kept windows are reported as their initial
eta. Kept windows that share no step with a re-optimised one are restored bit-exactly by
the loop after the last iteration, for either consensus.

Measured (benchmarks/consensus.md, seed 0, amax = 0.01). On pick-and-place B-D and a
sphere over setting A's table:
- collision-free 1.000;
- KL to the demos 47-230 instead of 2000-3040;
- jerk ratio 1.5-3.0 instead of 40-60;
- far-window KL 0-4 instead of 18-39.

On the 10 standard letters, KL 92-491 instead of 2070-3890, but collision-free below 0.99
on heee (0.978), and the pick-and-place ProMP conditioned on box 5 of setting C from the
depth-camera scene collides in 6.4 % of its samples. So the configs use it in joint space
only (`config.schema.check_choices`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.distributions.linalg import cholesky, masked_inverse, symmetrize
from torch_demoopt.optim.coupling import encounters
from torch_demoopt.optim.merge import _flat_index, _scatter_blocks, _scatter_vec
from torch_demoopt.optim.reps import (
    DemoTarget,
    StepInfo,
    _kl_guard,
    _log_ratio,
    solve_dual,
)
from torch_demoopt.optim.windows import Windows


@dataclass
class ChainTerms:
    """Information-form chain terms of W windows (module docstring, step 3).

    lam: (W, m, m) Sigma_w^-1 - pad(Sigma_w,seen^-1); h: (W, m) lam_w @ mu_w.
    """

    lam: Tensor
    h: Tensor


def capped_steps(active_t: Tensor) -> Tensor:
    """(T,) bool penalised steps -> (T,) bool steps whose windows are capped at ``amax``:
    the penalised steps and their neighbours (module docstring, step 2)."""
    capped = active_t.clone()
    capped[:-1] |= active_t[1:]
    capped[1:] |= active_t[:-1]
    return capped


def fit_encounter(
    diff: Tensor, coords: Tensor, q_mean: Tensor, g_mean: Tensor, g_cov: Tensor, w: Tensor
) -> tuple[Tensor, Tensor]:
    """`reps.rb_update` of one Gaussian on the coordinates of one encounter (step 4).

    p = g(x_rest | x_A) p(x_A) with p(x_A) the weighted fit of the samples on A, shrunk
    towards g_AA by k / (k + ESS), computed on the k columns of A only: the gain
    Sigma_g[:, A] Sigma_g,AA^-1 has no other columns, so the update costs M^2 k instead of
    the M^3 of `rb_update`'s masked (M, M) products (the iiwa: M = 105, k = 7-35).

    Args:
        diff: (N, M) samples minus q's mean; coords: (k,) long, the coordinates of A;
        q_mean: (M,) q's mean; g_mean, g_cov: (M,), (M, M) the Gaussian to update;
        w: (N,) the encounter's weights (any scale).
    Returns:
        new mean (M,), new covariance (M, M).
    """
    w = w / w.sum()
    ess = 1.0 / w.square().sum()
    d_a = diff[:, coords]  # (N, k)
    shift = w @ d_a  # (k,) weighted mean minus q's mean
    z = (1.0 - w.square().sum()).clamp_min(torch.finfo(diff.dtype).eps)
    c_a = symmetrize((d_a * w[:, None]).T @ d_a - torch.outer(shift, shift)) / z
    g_cols = g_cov[:, coords]  # (M, k)
    g_aa = g_cols[coords]  # (k, k)
    gain = torch.cholesky_solve(g_cols.T, cholesky(g_aa, "encounter covariance")).T  # (M, k)
    new_mean = g_mean + gain @ (q_mean[coords] + shift - g_mean[coords])
    k = coords.numel()
    lam = k / (k + ess)
    c_a = (1.0 - lam) * c_a + lam * g_aa
    new_cov = symmetrize(g_cov - gain @ g_cols.T + gain @ c_a @ gain.T)
    return new_mean, new_cov


def chain_terms(
    mean: Tensor, cov: Tensor, windows: Windows, prec: Tensor | None = None
) -> ChainTerms:
    """The chain terms of window Gaussians laid out by `windows`.

    Args:
        mean: (W, m) window means, flattened time-major.
        cov: (W, m, m) window covariances.
        windows: the layout (`Windows.seen_before` gives each window's overlap with the
            earlier ones).
        prec: (W, m, m) the inverses of `cov`, if already at hand.
    Returns:
        `ChainTerms`; `from_information` of them is `merge.chain_merge` of the windows.
    """
    dof = mean.shape[-1] // windows.size
    seen = windows.seen_before().to(mean.device).repeat_interleave(dof, dim=-1)  # (W, m)
    if prec is None:
        prec = symmetrize(torch.cholesky_inverse(cholesky(cov, "window covariance")))
    lam = symmetrize(prec - masked_inverse(cov, seen))
    return ChainTerms(lam, (lam @ mean[..., None])[..., 0])


def from_information(terms: ChainTerms, windows: Windows) -> TrajectoryGaussian:
    """Sum the padded chain terms into one Gaussian over the trajectory.

    Args:
        terms: lam (W, m, m), h (W, m) per window.
        windows: the layout the terms were computed for.
    Returns:
        mean (T, D), covariance (T*D, T*D): Lambda = sum_w pad(lam_w), mu = Lambda^-1 h.
    """
    dof = terms.h.shape[-1] // windows.size
    dim = windows.T * dof
    idx = _flat_index(windows, dof)  # (W, m) global flat index of each window coordinate
    lam = symmetrize(_scatter_blocks(terms.lam, idx, dim))  # (M, M)
    h = _scatter_vec(terms.h, idx, dim)  # (M,)
    chol = cholesky(lam, "global precision")
    mean = torch.cholesky_solve(h[:, None], chol)[:, 0]
    return TrajectoryGaussian.from_flat(mean, symmetrize(torch.cholesky_inverse(chol)), dof)


def interpolate_chain(
    demo: ChainTerms, policy: ChainTerms, a: Tensor, windows: Windows
) -> TrajectoryGaussian:
    """g: the chain of the per-window interpolations d_w^a_w q_w^(1-a_w) (step 3).

    Args:
        demo, policy: chain terms of d and q, (W, m, m) and (W, m).
        a: (W,) exponents in [0, 1].
        windows: the layout.
    Returns:
        g, mean (T, D), covariance (T*D, T*D).
    """
    a_vec = a[:, None]  # (W, 1)
    return from_information(
        ChainTerms(
            a_vec[..., None] * demo.lam + (1.0 - a_vec[..., None]) * policy.lam,
            a_vec * demo.h + (1.0 - a_vec) * policy.h,
        ),
        windows,
    )


@dataclass
class GlobalConsensus:
    """What the global step needs besides the iteration's samples, built once per run.

    windows: the layout; target: d per window (`reps.DemoTarget`, for the duals);
    demo_terms: d's chain terms; amax: the cap on a_w in windows that see a penalty;
    keep: (W,) bool windows kept at their initial distribution (warm start), or None;
    kept_terms: the initial chain terms (used where `keep`); kept_eta: (W,) their eta.
    """

    windows: Windows
    target: DemoTarget
    demo_terms: ChainTerms
    amax: float
    keep: Tensor | None = None
    kept_terms: ChainTerms | None = None
    kept_eta: Tensor | None = None

    @classmethod
    def build(
        cls,
        demo_windows: TrajectoryGaussian,
        target: DemoTarget,
        windows: Windows,
        amax: float,
        keep: Tensor | None = None,
        initial_windows: TrajectoryGaussian | None = None,
        eta_init: Tensor | None = None,
    ) -> GlobalConsensus:
        """Factorise what stays fixed during the run.

        Args:
            demo_windows: d's window marginals, batch (W,), mean (W, S, D).
            target: the same marginals factorised (`reps.DemoTarget`; the loop has it).
            windows: the layout.
            amax: cap on a_w in (0, 1].
            keep: (W,) bool, windows not re-optimised (warm start); None: all are.
            initial_windows: the starting policy's window marginals (needed with `keep`).
            eta_init: (W,) the starting duals (reported for kept windows), or None.
        """
        demo_terms = chain_terms(demo_windows.flat_mean, demo_windows.covariance, windows)
        kept_terms = None
        if keep is not None:
            kept_terms = chain_terms(initial_windows.flat_mean, initial_windows.covariance, windows)
        return cls(windows, target, demo_terms, float(amax), keep, kept_terms, eta_init)

    def step(
        self,
        x: Tensor,
        step_reward: Tensor,
        q_global: TrajectoryGaussian,
        B: float,  # noqa: N803
        epsilon: float,
        eta_init: Tensor | None,
        couple: Callable[[Tensor], Tensor],
    ) -> tuple[TrajectoryGaussian, StepInfo]:
        """One update of the global policy (module docstring, steps 1-5).

        Args:
            x: (N, T, D) the iteration's samples of `q_global`.
            step_reward: (N, T) their per-step rewards (<= 0, zero where nothing is penalised).
            q_global: q, mean (T, D), covariance (T*D, T*D).
            B: weight of KL(p || d); epsilon: bound on KL(p_w || q_w) per window [nats].
            eta_init: (W,) warm start of the duals (the previous iteration's eta), or None.
            couple: the iteration's `coupling.shared_weights` hook, (W, N) -> (W, N).
        Returns:
            the new global policy and a `reps.StepInfo` with one entry per window.
        """
        windows = self.windows
        n, horizon, dof = x.shape
        size, count = windows.size, windows.W
        starts = windows.starts.to(x.device)
        steps = windows.steps().to(x.device)  # (W, S)

        q_w = q_global.windows(starts, size)
        xw = windows.gather(x).reshape(count, n, size * dof)  # (W, N, m)
        reward = windows.sum_over_windows(step_reward)  # (W, N)
        active_t = (step_reward != 0).any(0)  # (T,)
        active = active_t[steps].repeat_interleave(dof, dim=-1)  # (W, m)

        # 1. per-window duals of eq. 3.17, as in reps.reps_step
        chol_q = cholesky(q_w.covariance, "policy covariance")
        prec_q = symmetrize(torch.cholesky_inverse(chol_q))
        diff = xw - q_w.flat_mean[:, None, :]  # (W, N, m) centred once (reps.reps_step)
        log_ratio = _log_ratio(diff, self.target.mean - q_w.flat_mean, self.target.prec, prec_q)
        eta = solve_dual(reward + B * log_ratio, B, epsilon, eta_init)
        tau = (B + eta).clamp_min(torch.finfo(x.dtype).tiny ** 0.5)
        a = B / tau

        # 2. trust region towards d where a window sees a penalty, or is one step from one
        a = torch.where(capped_steps(active_t)[steps].any(-1), a.clamp_max(self.amax), a)

        # 3. g in information form; kept windows enter with their initial terms
        policy = chain_terms(q_w.flat_mean, q_w.covariance, windows, prec_q)
        fit_t = active_t
        if self.keep is not None:
            policy = ChainTerms(
                torch.where(self.keep[:, None, None], self.kept_terms.lam, policy.lam),
                torch.where(self.keep[:, None], self.kept_terms.h, policy.h),
            )
            a = torch.where(self.keep, torch.zeros_like(a), a)
            covered = torch.zeros_like(active_t)
            covered[steps[~self.keep].reshape(-1)] = True
            fit_t = active_t & covered  # steps only kept windows see are not refitted
        g = interpolate_chain(self.demo_terms, policy, a, windows)

        # 4. p = g(x_rest | x_A) p(x_A), one obstacle encounter at a time
        g_w = g.windows(starts, size)
        logw = reward / tau[:, None] + _log_ratio(  # eq. 3.23 on the active marginals
            diff,
            g_w.flat_mean - q_w.flat_mean,
            masked_inverse(g_w.covariance, active),
            masked_inverse(q_w.covariance, active),
        )
        weights = couple(torch.softmax(logw, -1))  # (W, N), pooled per encounter
        p_mean, p_cov = g.flat_mean, g.covariance  # (M,), (M, M)
        x_centred = x.reshape(n, horizon * dof) - q_global.flat_mean  # (N, M), shared
        for t0, t1 in encounters(fit_t, size):
            overlap = ((steps >= t0) & (steps < t1)).any(-1)  # (W,)
            # the coupling gave every window overlapping the encounter the same weights
            pooled = weights[torch.nonzero(overlap)[0, 0]][None]  # (1, N)
            in_encounter = torch.zeros_like(fit_t)
            in_encounter[t0:t1] = fit_t[t0:t1]
            coords = torch.nonzero(in_encounter.repeat_interleave(dof))[:, 0]  # (k,)
            p_mean, p_cov = fit_encounter(
                x_centred, coords, q_global.flat_mean, p_mean, p_cov, pooled[0]
            )

        # 5. KL(p_w || q_w) <= epsilon in every window, one shared fraction
        p_w = TrajectoryGaussian.from_flat(p_mean, p_cov, dof).windows(starts, size)
        _, _, kl_step, fraction = _kl_guard(
            q_w.flat_mean, q_w.covariance, chol_q, p_w.flat_mean, p_w.covariance, epsilon, True
        )
        t = float(fraction[0])
        if t < 1.0:
            diff = p_mean - q_global.flat_mean
            p_mean = q_global.flat_mean + t * diff
            p_cov = symmetrize(
                (1 - t) * q_global.covariance + t * p_cov + t * (1 - t) * torch.outer(diff, diff)
            )
        if self.keep is not None and self.kept_eta is not None:
            eta = torch.where(self.keep, self.kept_eta, eta)
        info = StepInfo(
            eta=eta,
            ess=1.0 / weights.square().sum(-1),
            kl_step=kl_step,
            step_fraction=fraction,
            active=active.sum(-1),
        )
        return TrajectoryGaussian.from_flat(p_mean, p_cov, dof), info
