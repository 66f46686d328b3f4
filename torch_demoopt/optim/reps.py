"""Modified REPS: one policy update for a batch of windows (seed eqs. 3.3-3.23).

Problem (3.3), per window: maximise E_p[R] - B KL(p || d) subject to KL(p || q) <= epsilon.
Its solution (3.7) is p(x) ∝ exp(R(x) / (B + eta)) d(x)^a q(x)^(1 - a), a = B / (B + eta),
with eta the minimiser of the sample dual (3.17)

    D(eta) = eta eps + (B + eta) log (1/N) sum_i exp(f_i / (B + eta)),
    f_i = R_i + B (log d - log q)(x_i),

and the per-sample weights (3.23) w_i ∝ exp(f_i / (B + eta)).

What this module adds to the seed, and why (each a hole the seed leaves open):

* **Dual solver.** D is convex in tau = B + eta and dD/dtau = eps - KL(w || uniform), so
  eta* is the root of a monotone function: a bracketed Newton iteration on log tau, with
  bisection as fall-back, batched over windows. eta* = 0 when the bound is inactive
  (KL of the tau = B weights already <= eps). Log-sum-exp keeps it stable for any scale.

* **Rao-Blackwellised update.** The seed fits the new Gaussian by weighted ML from the
  weights (3.21-3.22). With few demos the density ratio d/q over a 20-80 dimensional window
  is extremely uneven, the effective sample size collapses, and the fit loses the variance
  of the demos even where no obstacle is near (docs/design-notes.md, facts 3 and 7). But the
  d- and q-part of the solution is a Gaussian in closed form: g_a ∝ d^a q^(1-a) (precisions
  and precision-weighted means interpolate). The reward only depends on the *active*
  coordinates A (the time steps where some sample is penalised: the hinge of eq. 3.2 is
  exactly zero elsewhere). Hence p(x) = g_a(x_F | x_A) p(x_A) exactly, and only p(x_A) is
  estimated from samples, with weights exp(R / tau) g_a(x_A) / q(x_A) on the
  low-dimensional active marginal. With no active step the update is exactly g_a, so the
  policy converges to the demo distribution deterministically (seed Figs. 3.7-3.8); with
  every step active it is the seed's weighted ML update (shrunk, see below).

* **Shrinkage.** The sample covariance of the active block is estimated from an effective
  sample size (ESS) that is often not much larger than its dimension k; it is shrunk
  towards the analytic covariance g_a by k / (k + ESS), the usual noise-to-signal weight,
  so estimation noise does not masquerade as a change of the policy (measured on LASA
  Leaf_1, window 21: collision-free 0.002 without, 1.000 with).

* **KL guard.** The bound holds for the sample distribution at eta*; the fitted Gaussian
  can still step further. Where KL(p || q) > eps the step is shortened by moment
  interpolation between q and p (always a valid covariance) until it holds.

The analytic part needs d only through its precision, factorised once (`DemoTarget`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.distributions.linalg import (
    cholesky,
    masked_inverse,
    symmetrize,
)

_GUARD_MIN_FRACTION = 1.0 / 32  # below this the guard takes no step at all


def reps_dual(eta: Tensor, f: Tensor, B: float, epsilon: float) -> Tensor:  # noqa: N803
    """Sample dual of seed eq. 3.17.

    Args:
        eta: (W,) or (W, E) Lagrange multipliers >= 0.
        f: (W, N) R_i + B (log d(x_i) - log q(x_i)).
    Returns:
        D(eta), same shape as eta.
    """
    tau = B + eta
    n = f.shape[-1]
    fb = f if eta.dim() == 1 else f[:, None, :]  # (W, [E,] N)
    fs = fb / tau[..., None]
    lse = torch.logsumexp(fs, -1) - math.log(n)
    return eta * epsilon + tau * lse


def reps_weights(f: Tensor, tau: Tensor) -> Tensor:
    """Normalised weights of seed eq. 3.23: (W, N) f and (W,) tau = B + eta -> (W, N)."""
    return torch.softmax(f / tau[..., None], -1)


def _weights_kl(f: Tensor, tau: Tensor) -> tuple[Tensor, Tensor]:
    """KL(w || uniform) and Var_w(f) / tau^2 for the weights at tau.

    Both from log w alone: KL = E_w[log w] + log N, and Var_w(f / tau) = Var_w(log w)
    because log w = f / tau - const.
    """
    logw = torch.log_softmax(f / tau[..., None], -1)
    wl = logw.exp() * logw
    first = wl.sum(-1)  # E_w[log w]
    second = (wl * logw).sum(-1)  # E_w[(log w)^2]
    return first + math.log(f.shape[-1]), (second - first.square()).clamp_min(0.0)


def solve_dual(
    f: Tensor,
    B: float,  # noqa: N803
    epsilon: float,
    eta_init: Tensor | None = None,
    max_iter: int = 60,
    rtol: float = 1e-6,
) -> Tensor:
    """eta* = argmin_{eta >= 0} of the dual (3.17), batched over windows.

    Safeguarded Newton on g(s) = epsilon - KL(w_tau || uniform), s = log tau, which
    increases with s (g'(s) = Var_w(f / tau) > 0), inside the bracket [log B, log tau_hi]:
    KL(w || uniform) <= log(N max w) <= (max f - min f) / tau, so tau_hi = (max f - min f)
    / epsilon has g >= 0. Every evaluation moves one end of the bracket to s; a Newton step
    that leaves it is replaced by bisection. The start is the warm start (the previous
    iteration's eta) or the large-tau estimate KL ~ Var(f) / (2 tau^2). It stops when
    |g| <= rtol epsilon or after a Newton step shorter than 1e-4 (its error is then of
    order 1e-8).

    Args:
        f: (W, N) R_i + B (log d - log q)(x_i).
        eta_init: (W,) warm start (the previous iteration's eta).
    Returns:
        (W,) eta* >= 0.
    """
    W = f.shape[0]  # noqa: N806
    tiny = 1e-12 if f.dtype == torch.float64 else 1e-6
    f = f - f.amax(-1, keepdim=True)  # the weights do not change; keeps exp finite
    tau_min = torch.full((W,), max(B, tiny), dtype=f.dtype, device=f.device)
    kl_min, _ = _weights_kl(f, tau_min)
    inactive = kl_min <= epsilon  # bound inactive at eta = 0 -> eta* = 0
    lo = tau_min.log()
    hi = torch.maximum(tau_min, -f.amin(-1) / epsilon).log()  # max f = 0 after the shift
    hi = torch.where(inactive, lo, hi)  # nothing to solve there
    if eta_init is None:
        s = torch.sqrt(f.var(-1, unbiased=False) / (2 * epsilon)).clamp_min(tiny).log()
    else:
        s = (B + eta_init.to(f)).clamp_min(tiny).log()
    s = torch.minimum(torch.maximum(s, lo), hi)
    tol = rtol * epsilon
    for _ in range(max_iter):
        kl, dkl = _weights_kl(f, s.exp())  # g(s) = eps - kl, g'(s) = dkl
        g = epsilon - kl
        below = g < 0
        lo = torch.where(below, s, lo)
        hi = torch.where(below, hi, s)
        newton = s - g / dkl.clamp_min(tiny)
        inside = (newton > lo) & (newton < hi)  # False for NaN too
        done = (g.abs() <= tol) | ((hi - lo) < 1e-12)
        s_new = torch.where(done, s, torch.where(inside, newton, 0.5 * (lo + hi)))
        # a Newton step this short leaves an error of its square (quadratic convergence):
        # take it without evaluating again
        done = done | (inside & ((newton - s).abs() < 1e-4))
        s = s_new
        if bool(done.all()):
            break
    eta = (s.exp() - B).clamp_min(0.0)
    return torch.where(inactive, torch.zeros_like(eta), eta)


@dataclass
class StepInfo:
    """Diagnostics of one batched REPS step; every field is (W,)."""

    eta: Tensor
    ess: Tensor  # effective sample size of the active-marginal weights
    kl_step: Tensor  # KL(p || q) of the accepted step
    step_fraction: Tensor  # 1 unless the KL guard shortened the step
    active: Tensor  # number of active coordinates


@dataclass
class DemoTarget:
    """The demonstration distribution per window, factorised once for all iterations.

    mean (W, m), chol (W, m, m) lower Cholesky factor of the covariance,
    prec (W, m, m) its inverse and prec_mean (W, m) = prec @ mean.
    """

    mean: Tensor
    chol: Tensor
    prec: Tensor
    prec_mean: Tensor

    @classmethod
    def from_moments(cls, mean: Tensor, cov: Tensor) -> DemoTarget:
        chol = cholesky(cov, "demonstration covariance")
        prec = symmetrize(torch.cholesky_inverse(chol))
        return cls(mean, chol, prec, (prec @ mean[..., None])[..., 0])


def _log_ratio(diff: Tensor, delta: Tensor, prec_num: Tensor, prec_den: Tensor) -> Tensor:
    """log N(x; mu + delta, P_num^-1) - log N(x; mu, P_den^-1) up to a per-window constant.

    Args:
        diff: (W, N, m) samples minus mu (the policy's mean: the samples are centred on it);
        delta: (W, m) offset of the numerator's mean from mu;
        prec_num, prec_den: (W, m, m) precisions; a masked precision (zero off the active
            block, `masked_inverse`) gives the ratio of the active marginals.
    Returns:
        (W, N) -1/2 diff^T (P_num - P_den) diff + diff^T P_num delta.

    The optimiser needs log-densities only inside the dual (3.17) and the weights (3.23),
    both invariant to adding a constant per window to every sample's f, so normalisers are
    never computed. Both quadratic forms are expanded around the samples' own centre: one
    fused batched product with the precision difference instead of two products, and the
    centred samples are computed once per REPS step for every ratio and the moments (on
    the letter benchmark the quadratic forms were 29 % of a run before). Centring on the
    policy mean keeps the cancellation small: the samples lie a few standard deviations
    from it.
    """
    lin = (prec_num @ delta[..., None]).mT  # (W, 1, m)
    # (diff (P_num - P_den) - 2 lin) . diff = quad - 2 lin . diff, in one fused product
    y = torch.baddbmm(lin, diff, prec_num - prec_den, beta=-2.0)
    return y.mul_(diff).sum(-1).mul_(-0.5)


def reps_step(
    x: Tensor,
    reward: Tensor,
    active: Tensor,
    q_mean: Tensor,
    q_cov: Tensor,
    target: DemoTarget,
    B: float,  # noqa: N803
    epsilon: float,
    eta_init: Tensor | None = None,
    couple: Callable[[Tensor], Tensor] | None = None,
    shared_step: bool = False,
    kl_guard: bool = True,
) -> tuple[Tensor, Tensor, StepInfo]:
    """One modified-REPS update of W window Gaussians at once.

    Args:
        x: (W, N, m) samples of each window from q (flattened time-major, m = S*D).
        reward: (W, N) reward of each sample over its window.
        active: (W, m) bool, coordinates the reward depends on (see module docstring).
        q_mean, q_cov: (W, m), (W, m, m) current policy per window.
        target: the demonstration distribution d per window (`DemoTarget`).
        B: weight of KL(p || d); epsilon: bound on KL(p || q) [nats].
        eta_init: (W,) warm start for the dual.
        couple: optional hook mapping the normalised weights (W, N) to the weights the
            fits use (W, N), see `optim.coupling`.
        shared_step: shorten all windows by the same fraction when the KL guard acts
            (coupled windows must stay consistent with each other).
        kl_guard: enforce KL(p || q) <= epsilon on the fitted Gaussian (see module docstring).
    Returns:
        new mean (W, m), new covariance (W, m, m), StepInfo.
    """
    chol_q = cholesky(q_cov, "policy covariance")
    prec_q = symmetrize(torch.cholesky_inverse(chol_q))
    diff = x - q_mean[:, None, :]  # (W, N, m) the samples centred on q, shared below
    # log d - log q up to a per-window constant (irrelevant to eta* and the weights)
    log_ratio = _log_ratio(diff, target.mean - q_mean, target.prec, prec_q)
    f = reward + B * log_ratio
    eta = solve_dual(f, B, epsilon, eta_init)
    tau = (B + eta).clamp_min(torch.finfo(x.dtype).tiny ** 0.5)
    g_mean, g_cov = interpolate(q_mean, prec_q, target, B / tau)
    new_mean, new_cov, ess = _sampled_fit(
        x, reward, active, q_mean, q_cov, g_mean, g_cov, tau, couple, diff
    )
    new_mean, new_cov, kl_step, frac = _kl_guard(
        q_mean,
        q_cov,
        chol_q,
        new_mean,
        new_cov,
        epsilon if kl_guard else math.inf,
        shared_step,
        prec_q,
    )
    info = StepInfo(eta=eta, ess=ess, kl_step=kl_step, step_fraction=frac, active=active.sum(-1))
    return new_mean, new_cov, info


def interpolate(
    q_mean: Tensor, prec_q: Tensor, target: DemoTarget, a: Tensor
) -> tuple[Tensor, Tensor]:
    """g_a ∝ d^a q^(1-a): precisions and precision-weighted means interpolate.

    Args:
        q_mean: (W, m); prec_q: (W, m, m) precision of q;
        target: d per window; a: (W,) exponents B / (B + eta) in [0, 1].
    Returns:
        mean (W, m), covariance (W, m, m) of g_a.
    """
    a = a[:, None]
    prec_g = symmetrize(a[..., None] * target.prec + (1.0 - a[..., None]) * prec_q)
    chol_g = cholesky(prec_g, "interpolated precision")
    h = a * target.prec_mean + (1.0 - a) * (prec_q @ q_mean[..., None])[..., 0]
    g_mean = torch.cholesky_solve(h[..., None], chol_g)[..., 0]
    return g_mean, symmetrize(torch.cholesky_inverse(chol_g))


def _sampled_fit(
    x: Tensor,
    reward: Tensor,
    active: Tensor,
    q_mean: Tensor,
    q_cov: Tensor,
    g_mean: Tensor,
    g_cov: Tensor,
    tau: Tensor,
    couple: Callable[[Tensor], Tensor] | None,
    diff: Tensor,
) -> tuple[Tensor, Tensor, Tensor]:
    """`rb_update` on the windows with an active coordinate; the others' update is g_a.

    A window without active coordinates has zero reward on every sample, uniform weights
    and p = g_a exactly (module docstring), which `rb_update` would return after products
    with zero matrices. Skipping them is exact (the coupling pools only windows that
    contain an active step) and halves the fit's work on the letter benchmark, where about
    15 of the 31 windows see a penalty.
    """
    rows = active.any(-1)  # (W,)
    if bool(rows.all()):
        return rb_update(x, reward, active, q_mean, q_cov, g_mean, g_cov, tau, couple, diff)
    W, N = reward.shape  # noqa: N806
    new_mean, new_cov = g_mean.clone(), g_cov.clone()
    ess = torch.full_like(tau, float(N))  # 1 / sum(w^2) of uniform weights
    if not bool(rows.any()):
        return new_mean, new_cov, ess
    idx = rows.nonzero()[:, 0]
    couple_rows = None
    if couple is not None:

        def couple_rows(w: Tensor) -> Tensor:
            full = w.new_full((W, N), 1.0 / N)  # the skipped windows' uniform weights
            full[idx] = w
            return couple(full)[idx]

    new_mean[idx], new_cov[idx], ess[idx] = rb_update(
        x[idx],
        reward[idx],
        active[idx],
        q_mean[idx],
        q_cov[idx],
        g_mean[idx],
        g_cov[idx],
        tau[idx],
        couple_rows,
        diff[idx],
    )
    return new_mean, new_cov, ess


def rb_update(
    x: Tensor,
    reward: Tensor,
    active: Tensor,
    q_mean: Tensor,
    q_cov: Tensor,
    g_mean: Tensor,
    g_cov: Tensor,
    tau: Tensor,
    couple: Callable[[Tensor], Tensor] | None = None,
    diff: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """The Rao-Blackwellised fit: p = g_a(x_F | x_A) p(x_A), p(x_A) from weighted samples.

    Args:
        x: (W, N, m) samples from q; reward: (W, N); active: (W, m) bool;
        q_mean, q_cov: q per window; g_mean, g_cov: g_a per window; tau: (W,) B + eta;
        couple: optional hook on the normalised weights (see `reps_step`).
        diff: (W, N, m) x - q_mean when the caller has it already.
    Returns:
        new mean (W, m), new covariance (W, m, m), effective sample size (W,).
    """
    if diff is None:
        diff = x - q_mean[:, None, :]
    prec_g_a = masked_inverse(g_cov, active)  # (W, m, m), zero off the active block
    # log g_a(x_A) - log q(x_A) up to a per-window constant (cancels in the softmax)
    logw = reward / tau[:, None] + _log_ratio(
        diff, g_mean - q_mean, prec_g_a, masked_inverse(q_cov, active)
    )
    w = torch.softmax(logw, -1)
    if couple is not None:
        w = couple(w)
    w = w / w.sum(-1, keepdim=True)
    ess = 1.0 / w.square().sum(-1)
    # weighted ML moments (eqs. 3.21-3.22, `weighted_moments`) from the centred samples:
    # sum_i w_i (x_i - m)(x_i - m)^T = sum_i w_i d_i d_i^T - (m - mu_q)(m - mu_q)^T
    shift = (w[:, None, :] @ diff)[:, 0]  # (W, m) weighted mean minus q's mean
    z = (1.0 - w.square().sum(-1)).clamp_min(torch.finfo(x.dtype).eps)
    second = (diff * w[..., None]).mT @ diff
    c_a = symmetrize(second - shift[:, :, None] * shift[:, None, :]) / z[:, None, None]
    m_a = q_mean + shift
    gain = g_cov @ prec_g_a  # (W, m, m), zero columns off A
    m_hat = torch.where(active, m_a, g_mean)
    new_mean = g_mean + (gain @ (m_hat - g_mean)[..., None])[..., 0]
    # shrink the sample covariance towards the analytic one by the estimate's noise level
    dim_a = active.sum(-1).to(x.dtype)
    lam = (dim_a / (dim_a + ess))[:, None, None]
    c_a = (1.0 - lam) * c_a + lam * g_cov
    new_cov = symmetrize(g_cov - gain @ g_cov + gain @ c_a @ gain.mT)
    return new_mean, new_cov, ess


def _kl_guard(
    q_mean: Tensor,
    q_cov: Tensor,
    chol_q: Tensor,
    p_mean: Tensor,
    p_cov: Tensor,
    epsilon: float,
    shared: bool = False,
    prec_q: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Shorten steps whose KL(p || q) exceeds epsilon (moment interpolation towards q).

    The step p_t = (1 - t) q + t p in moments (mean, and covariance plus the spread of the
    means, so p_t is always a valid Gaussian) is halved until KL(p_t || q) <= epsilon, at
    most down to 1/32 and then to no step at all. `shared`: one t for all windows.
    prec_q: q's precision (W, m, m) when the caller has it (else from `chol_q`).

    KL (seed eq. 2.3) in precision form, 1/2 [tr(P_q S_p) + d^T P_q d - m + log|S_q| -
    log|S_p|]: q's factors are computed once, p's Cholesky factor is the positive
    definiteness test the loop needs anyway (fewer operations than `kl_divergence`).
    """
    if not bool(torch.isfinite(p_cov).all() & torch.isfinite(p_mean).all()):
        # a NaN step would never satisfy the bound, and even the empty step 0 * NaN is NaN
        raise FloatingPointError("the REPS step to be bounded (KL guard) is not finite")
    if prec_q is None:
        prec_q = symmetrize(torch.cholesky_inverse(chol_q))
    m = q_mean.shape[-1]
    logdet_q = 2.0 * chol_q.diagonal(dim1=-2, dim2=-1).log().sum(-1)  # (W,)
    diff = p_mean - q_mean  # (W, m)
    limit = epsilon * (1 + 1e-6)
    mean, cov = p_mean, p_cov
    t = torch.ones_like(p_mean[:, 0])
    while True:
        chol, info = torch.linalg.cholesky_ex(cov)
        ok = info == 0
        delta = mean - q_mean
        logdet_p = 2.0 * chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        kl = 0.5 * (
            (prec_q * cov).sum((-2, -1))
            + ((delta[:, None, :] @ prec_q)[:, 0] * delta).sum(-1)
            - m
            + logdet_q
            - logdet_p
        )
        kl = torch.where(ok, kl, torch.full_like(kl, math.inf))
        over = kl > limit
        if shared:
            over = over.any().expand_as(over)
        if not bool(over.any()):
            break
        t = torch.where(over, torch.where(t > _GUARD_MIN_FRACTION, 0.5 * t, 0.0), t)
        tt = t[:, None, None]
        mean = q_mean + t[:, None] * diff
        cov = symmetrize(
            (1 - tt) * q_cov + tt * p_cov + tt * (1 - tt) * diff[:, :, None] * diff[:, None, :]
        )
    return mean, cov, kl, t
