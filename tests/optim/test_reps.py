"""Modified REPS: dual (3.17), weights (3.23), the KL bound, the Rao-Blackwellised update."""

import math

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian, kl_divergence
from torch_demoopt.optim.reps import (
    DemoTarget,
    _kl_guard,
    _sampled_fit,
    rb_update,
    reps_dual,
    reps_step,
    reps_weights,
    solve_dual,
)

DT = torch.float64


def _f(W=3, N=64, seed=0, scale=5.0):
    g = torch.Generator().manual_seed(seed)
    return scale * torch.randn(W, N, generator=g, dtype=DT)


@pytest.mark.parametrize("B", [0.0, 0.5, 2.0])
@pytest.mark.parametrize("epsilon", [0.1, 1.0])
def test_dual_minimiser_matches_brute_force(B, epsilon):
    f = _f()
    eta = solve_dual(f, B, epsilon)
    grid = torch.logspace(-6, 4, 20001, dtype=DT)  # eta candidates
    values = reps_dual(grid.expand(3, -1), f, B, epsilon)  # (W, E)
    best = grid[values.argmin(-1)]
    d_star = reps_dual(eta, f, B, epsilon)
    d_grid = values.amin(-1)
    # the minimiser found is at least as good as the best grid point (up to grid resolution)
    assert torch.all(d_star <= d_grid + 1e-6 * d_grid.abs().clamp_min(1.0))
    assert_close(eta, best, rtol=2e-3, atol=2e-5)


def test_dual_bound_inactive_gives_eta_zero():
    f = 1e-3 * _f()  # nearly equal weights: KL(w || uniform) tiny at eta = 0
    eta = solve_dual(f, B=1.0, epsilon=1.0)
    assert torch.all(eta == 0)


def test_weights_match_eq_323_and_respect_bound():
    f = _f()
    B, epsilon = 1.0, 0.5
    eta = solve_dual(f, B, epsilon)
    w = reps_weights(f, B + eta)
    ref = torch.exp(f / (B + eta)[:, None])
    assert_close(w, ref / ref.sum(-1, keepdim=True))
    kl = (w * torch.log(w * f.shape[-1])).sum(-1)
    assert torch.all(kl <= epsilon * (1 + 1e-5))
    assert_close(kl, torch.full_like(kl, epsilon), rtol=1e-4, atol=1e-6)  # active bound


def _window_problem(m=4, W=2, N=400, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(W, m, m, generator=g, dtype=DT)
    d_cov = a @ a.mT / m + 0.3 * torch.eye(m, dtype=DT)
    d_mean = torch.randn(W, m, generator=g, dtype=DT)
    q_cov = 2.0 * torch.eye(m, dtype=DT).expand(W, m, m).clone()
    q_mean = torch.zeros(W, m, dtype=DT)
    q = TrajectoryGaussian.from_flat(q_mean, q_cov, 1)
    x = q.sample(N, g).reshape(W, N, m)
    return x, q_mean, q_cov, d_mean, d_cov


@pytest.mark.parametrize("epsilon", [0.05, 0.5, 2.0])
def test_step_respects_kl_bound(epsilon):
    x, qm, qc, dm, dc = _window_problem()
    reward = -((x - 1.0).square().sum(-1))  # pulls towards (1, ..., 1)
    active = torch.ones(x.shape[0], x.shape[-1], dtype=torch.bool)
    mean, cov, info = reps_step(
        x, reward, active, qm, qc, DemoTarget.from_moments(dm, dc), B=1.0, epsilon=epsilon
    )
    kl = kl_divergence(mean, torch.linalg.cholesky(cov), qm, torch.linalg.cholesky(qc))
    assert torch.all(kl <= epsilon * (1 + 1e-5))
    assert_close(kl, info.kl_step)
    assert torch.all(torch.linalg.eigvalsh(cov) > 0)


@pytest.mark.parametrize("where", ["mean", "covariance"])
def test_kl_guard_refuses_a_non_finite_step_instead_of_looping(where):
    # a NaN covariance never passes the bound, and the empty step 0 * NaN is still NaN: the
    # guard used to halve forever
    x, qm, qc, _, _ = _window_problem()
    pm, pc = qm + 0.1, qc.clone()
    if where == "mean":
        pm[1, 0] = float("nan")
    else:
        pc[1, 0, 0] = float("nan")
    with pytest.raises(FloatingPointError, match="KL guard"):
        _kl_guard(qm, qc, torch.linalg.cholesky(qc), pm, pc, 0.5)


def test_no_active_coordinates_gives_the_analytic_geometric_interpolation():
    x, qm, qc, dm, dc = _window_problem()
    reward = torch.zeros(x.shape[:2], dtype=DT)
    active = torch.zeros(x.shape[0], x.shape[-1], dtype=torch.bool)
    mean, cov, info = reps_step(
        x, reward, active, qm, qc, DemoTarget.from_moments(dm, dc), B=1.0, epsilon=1e6
    )
    # huge bound: eta* = 0, a = 1, the step lands exactly on d
    assert torch.all(info.eta == 0)
    assert_close(mean, dm, rtol=1e-8, atol=1e-8)
    assert_close(cov, dc, rtol=1e-8, atol=1e-8)
    # with a binding bound the result is g_a: precision and precision-mean interpolate
    mean2, cov2, info2 = reps_step(
        x,
        reward,
        active,
        qm,
        qc,
        DemoTarget.from_moments(dm, dc),
        B=1.0,
        epsilon=0.2,
        kl_guard=False,
    )
    assert torch.all(info2.eta > 0)
    a = (1.0 / (1.0 + info2.eta))[:, None, None]
    prec_d, prec_q = torch.linalg.inv(dc), torch.linalg.inv(qc)
    prec = a * prec_d + (1 - a) * prec_q
    assert_close(torch.linalg.inv(cov2), prec, rtol=1e-6, atol=1e-6)
    h = (a * prec_d @ dm[..., None] + (1 - a) * prec_q @ qm[..., None])[..., 0]
    assert_close(mean2, torch.linalg.solve(prec, h), rtol=1e-6, atol=1e-6)


def test_all_active_step_with_b_uses_the_weights_of_eq_323():
    # f = R + B (log d - log q) from torch's own densities: every term of the log ratio counts
    from torch.distributions import MultivariateNormal

    x, qm, qc, dm, dc = _window_problem(N=300)
    reward = -x[..., 0].square()
    active = torch.ones(x.shape[0], x.shape[-1], dtype=torch.bool)
    B = 1.0  # noqa: N806
    target = DemoTarget.from_moments(dm, dc)
    mean, _, info = reps_step(x, reward, active, qm, qc, target, B=B, epsilon=0.3, kl_guard=False)
    log_d = MultivariateNormal(dm[:, None], dc[:, None]).log_prob(x)
    log_q = MultivariateNormal(qm[:, None], qc[:, None]).log_prob(x)
    w = torch.softmax((reward + B * (log_d - log_q)) / (B + info.eta)[:, None], -1)  # eq. 3.23
    assert_close(mean, (w[..., None] * x).sum(1), rtol=1e-6, atol=1e-6)


def test_kl_guard_shortens_by_moment_interpolation():
    # p_t = (1 - t) q + t p in moments: the mean moves by t, the covariance mixes and gains
    # the spread of the two means, t (1 - t) delta delta^T
    x, qm, qc, dm, dc = _window_problem()
    pm, pc = qm + 3.0, 0.5 * qc
    mean, cov, kl, t = _kl_guard(qm, qc, torch.linalg.cholesky(qc), pm, pc, 0.5)
    assert bool((t < 1).all()) and bool((t > 0).all())
    tt = t[:, None, None]
    delta = pm - qm
    assert_close(mean, qm + t[:, None] * delta)
    want = (1 - tt) * qc + tt * pc + tt * (1 - tt) * delta[:, :, None] * delta[:, None, :]
    assert_close(cov, want)
    ref = kl_divergence(mean, torch.linalg.cholesky(cov), qm, torch.linalg.cholesky(qc))
    assert_close(kl, ref)
    assert bool((kl <= 0.5 * (1 + 1e-6)).all())


def test_all_active_reduces_to_shrunk_weighted_ml():
    x, qm, qc, dm, dc = _window_problem(N=300)
    reward = -x[..., 0].square()
    active = torch.ones(x.shape[0], x.shape[-1], dtype=torch.bool)
    mean, cov, info = reps_step(
        x,
        reward,
        active,
        qm,
        qc,
        DemoTarget.from_moments(dm, dc),
        B=0.0,
        epsilon=0.3,
        kl_guard=False,
    )
    # B = 0: plain REPS, weights exp(R / eta); the fit is the weighted ML fit (3.21-3.22)
    w = torch.softmax(reward / info.eta[:, None], -1)
    ref_mean = (w[..., None] * x).sum(1)
    diff = x - ref_mean[:, None]
    ref_cov = (diff * w[..., None]).mT @ diff / (1 - w.square().sum(-1))[:, None, None]
    # shrunk towards the analytic part (here q itself, as B = 0) by dim / (dim + ESS)
    ess = 1.0 / w.square().sum(-1)
    lam = (x.shape[-1] / (x.shape[-1] + ess))[:, None, None]
    assert_close(info.ess, ess)
    assert_close(mean, ref_mean, rtol=1e-6, atol=1e-6)
    assert_close(cov, (1 - lam) * ref_cov + lam * qc, rtol=1e-6, atol=1e-6)
    assert torch.all(info.ess > 1)


def test_float32_step_is_finite():
    x, qm, qc, dm, dc = (t.float() for t in _window_problem())
    reward = -x.square().sum(-1)
    active = torch.ones(x.shape[0], x.shape[-1], dtype=torch.bool)
    mean, cov, info = reps_step(
        x, reward, active, qm, qc, DemoTarget.from_moments(dm, dc), B=1.0, epsilon=0.5
    )
    assert mean.dtype == torch.float32 and torch.isfinite(mean).all() and torch.isfinite(cov).all()
    assert math.isfinite(float(info.eta.max()))


@pytest.mark.parametrize("with_couple", [False, True])
def test_windows_without_active_coordinates_skip_the_sampled_fit_exactly(with_couple):
    """`_sampled_fit` fits only the windows with an active coordinate; the result equals
    `rb_update` over every window (whose update of an inactive window is g_a)."""
    x, qm, qc, dm, dc = _window_problem(m=4, W=4, N=300, seed=3)
    active = torch.tensor(
        [[False] * 4, [True, True, False, False], [False] * 4, [True] * 4]
    )  # windows 0 and 2 see nothing
    reward = -(x * active[:, None, :]).square().sum(-1)  # zero exactly off the active block
    g_mean, g_cov = dm, dc  # any Gaussian serves as the analytic part here
    tau = torch.tensor([1.5, 2.0, 0.7, 3.0], dtype=DT)
    diff = x - qm[:, None, :]
    calls = []

    def couple(w):  # pools windows 1 and 3, as one encounter would
        calls.append(w.shape)
        out = w.clone()
        out[[1, 3]] = w[[1, 3]].mean(0)
        return out

    hook = couple if with_couple else None
    full = rb_update(x, reward, active, qm, qc, g_mean, g_cov, tau, hook, diff)
    skipped = _sampled_fit(x, reward, active, qm, qc, g_mean, g_cov, tau, hook, diff)
    for a, b in zip(full, skipped, strict=True):
        assert_close(b, a, rtol=1e-12, atol=1e-12)
    assert_close(skipped[0][[0, 2]], g_mean[[0, 2]], rtol=0, atol=0)  # exactly g_a
    assert_close(skipped[1][[0, 2]], g_cov[[0, 2]], rtol=0, atol=0)
    assert_close(skipped[2][[0, 2]], torch.full((2,), 300.0, dtype=DT))  # uniform weights
    if with_couple:
        assert all(s == (4, 300) for s in calls)  # the hook always sees every window


def test_sampled_fit_with_no_active_window_is_g():
    x, qm, qc, dm, dc = _window_problem(m=3, W=2, N=50)
    active = torch.zeros(2, 3, dtype=torch.bool)
    reward = torch.zeros(2, 50, dtype=DT)
    tau = torch.ones(2, dtype=DT)
    mean, cov, ess = _sampled_fit(x, reward, active, qm, qc, dm, dc, tau, None, x - qm[:, None])
    assert_close(mean, dm, rtol=0, atol=0)
    assert_close(cov, dc, rtol=0, atol=0)
    assert_close(ess, torch.full((2,), 50.0, dtype=DT))
