"""Tests for the Constrained-ProMP baseline (torch_demoopt/baselines/cpmp.py)."""

import math

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.baselines.cpmp import (
    CPMPConfig,
    collision_probability,
    constrained_promp,
    fit_demos_promp,
    step_marginals,
    unscented_distance_moments,
    validate,
    weight_kl,
)
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.promp import GaussianBasis, ProMP, linear_phase
from torch_demoopt.promp.pipeline import trajectory_gaussian

F64 = torch.float64
FAST = dict(n_basis=8)


# ------------------------------------------------------------------ helpers
def circle_sdf(center, radius):
    def sdf(p):
        c = torch.as_tensor(center, dtype=p.dtype, device=p.device)
        return torch.linalg.vector_norm(p - c, dim=-1) - radius

    return sdf


def synthetic_demos(K=6, T=30, dtype=F64):  # noqa: N803
    """K smooth arcs from (0, 0) to (10, 0), bulging by -0.5..1.5 (mean bulge 0.5)."""
    g = torch.Generator().manual_seed(3)
    s = torch.linspace(0.0, 1.0, T, dtype=dtype)
    bulge = torch.linspace(-0.5, 1.5, K, dtype=dtype)[torch.randperm(K, generator=g)]
    wiggle = 0.1 * torch.randn(K, 1, generator=g, dtype=dtype)
    x = 10.0 * s + wiggle * torch.sin(2 * math.pi * s)
    y = bulge[:, None] * torch.sin(math.pi * s)
    return torch.stack([x.expand(K, T), y], -1)  # (K, T, 2)


def mc_step_probability(dist, sdf, n, seed=0):
    """(T,) Monte-Carlo P(sdf(x_t) <= 0) from n samples of a trajectory Gaussian."""
    x = dist.sample(n, torch.Generator().manual_seed(seed))
    return (sdf(x) <= 0).to(dist.mean.dtype).mean(0)


@pytest.fixture(scope="module")
def obstacle_run():
    demos = synthetic_demos()
    mean = demos.mean(0)
    center = mean[15]  # on the mean path, mid-movement
    sdf = circle_sdf(center.tolist(), 1.0)
    res = constrained_promp(demos, sdf, CPMPConfig(**FAST))
    return demos, sdf, res


# --------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "changes",
    [
        dict(alpha=0.0),
        dict(alpha=0.5),
        dict(alpha=float("nan")),
        dict(n_basis=1),
        dict(n_basis=3.0),
        dict(width=0.0),
        dict(ridge=-1.0),
        dict(sigma_w_reg=0.0),
        dict(outer_iterations=0),
        dict(inner_iterations=True),
        dict(history_size=0),
        dict(tol=-1e-3),
        dict(kl_tol=float("inf")),
        dict(rho=0.0),
        dict(rho_growth=0.5),
        dict(rho=10.0, rho_max=1.0),
        dict(kappa=-1.0),
    ],
)
def test_validate_rejects_bad_config(changes):
    with pytest.raises(UserInputError, match="cpmp\\."):
        validate(CPMPConfig(**changes))


def test_validate_accepts_defaults():
    validate(CPMPConfig())
    validate(CPMPConfig(n_basis=10, width=0.01, kappa=0.0))


def test_bad_inputs_raise():
    demos = synthetic_demos(K=3, T=12)
    sdf = circle_sdf((5.0, 0.0), 1.0)
    with pytest.raises(UserInputError, match="shape \\(K, T, D\\)"):
        constrained_promp(demos[:1], sdf)
    with pytest.raises(UserInputError, match="shape \\(K, T, D\\)"):
        constrained_promp(demos[0], sdf)
    bad = demos.clone()
    bad[2, 4, 1] = float("nan")
    with pytest.raises(UserInputError, match="demonstration 2"):
        constrained_promp(bad, sdf)
    with pytest.raises(UserInputError, match="callable"):
        constrained_promp(demos, "not an sdf")
    with pytest.raises(UserInputError, match="safety_radius"):
        constrained_promp(demos, sdf, safety_radius=-1.0)
    with pytest.raises(UserInputError, match="CPMPConfig"):
        constrained_promp(demos, sdf, config={"alpha": 0.01})
    with pytest.raises(UserInputError, match="distances"):
        constrained_promp(demos, lambda p: p.sum(-1, keepdim=True), CPMPConfig(n_basis=4))
    with pytest.raises(UserInputError, match="NaN"):
        constrained_promp(demos, lambda p: p[..., 0] * float("nan"), CPMPConfig(n_basis=4))
    promp = ProMP.fit(demos, GaussianBasis(4))
    with pytest.raises(UserInputError, match="T=None"):
        collision_probability(promp, sdf)
    with pytest.raises(UserInputError, match="ProMP, a TrajectoryGaussian"):
        collision_probability(torch.zeros(12, 2), sdf)


# ------------------------------------------------------------ unscented moments
def test_unscented_is_exact_for_a_half_plane():
    """For a linear sdf n.x - b the distance is Gaussian: m = n.mu - b, s^2 = n^T P n."""
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(7, 3, generator=g, dtype=F64)
    a = torch.randn(7, 3, 3, generator=g, dtype=F64)
    cov = a @ a.mT + 0.1 * torch.eye(3, dtype=F64)
    n = torch.tensor([0.6, 0.0, 0.8], dtype=F64)
    m, s = unscented_distance_moments(mean, cov, lambda p: p @ n - 0.5, safety_radius=0.2)
    assert_close(m, mean @ n - 0.7, rtol=1e-12, atol=1e-12)
    assert_close(s, torch.einsum("i,tij,j->t", n, cov, n).sqrt(), rtol=1e-12, atol=1e-12)
    p = collision_probability((mean, cov), lambda p: p @ n - 0.5, safety_radius=0.2)
    assert_close(p, torch.special.ndtr(-(mean @ n - 0.7) / s), rtol=1e-12, atol=1e-14)


def test_unscented_moments_gradcheck():
    sdf = circle_sdf((0.3, -0.2), 0.5)
    mean = torch.tensor([[1.0, 0.5], [0.2, 1.1]], dtype=F64, requires_grad=True)
    a = torch.tensor([[[0.3, 0.0], [0.1, 0.2]], [[0.25, 0.0], [-0.05, 0.4]]], dtype=F64)
    cov = (a @ a.mT).requires_grad_(True)

    def f(mean, cov):
        m, s = unscented_distance_moments(mean, 0.5 * (cov + cov.mT), sdf)
        return m, s

    assert torch.autograd.gradcheck(f, (mean, cov), eps=1e-6, atol=1e-7)


def test_unscented_probability_matches_monte_carlo():
    """A straight Gaussian path passing a circle: per-step P(sdf <= 0), UT against 1e5 samples."""
    T = 21  # noqa: N806
    s = torch.linspace(0.0, 1.0, T, dtype=F64)
    mean = torch.stack([10.0 * s, torch.zeros_like(s)], -1)
    # smooth, correlated per-DoF covariance (squared-exponential over time) plus a little iid
    k = 0.09 * torch.exp(-0.5 * (s[:, None] - s[None, :]).square() / 0.2**2)
    cov = torch.kron(k + 1e-4 * torch.eye(T, dtype=F64), torch.diag(torch.tensor([1.0, 1.5])))
    dist = TrajectoryGaussian(mean, cov.to(F64))
    sdf = circle_sdf((5.0, 2.5), 2.0)  # 0.5 clearance at the middle step, std 0.37 there
    p_ut = collision_probability(dist, sdf)
    p_mc = mc_step_probability(dist, sdf, 100_000)
    assert float(p_mc.max()) > 0.05  # the comparison is about real probabilities
    # MC std <= 9e-4; the Gaussian approximation of the curved distance adds about as much
    assert_close(p_ut, p_mc, atol=4e-3, rtol=0.05)
    # the same moments from a ProMP (marginals through its basis) and from the tuple form
    m_t, c_t = step_marginals(dist)
    assert_close(collision_probability((m_t, c_t), sdf, T), p_ut, rtol=1e-12, atol=1e-15)


def test_step_marginals_of_a_promp():
    demos = synthetic_demos(K=4, T=15)
    promp = ProMP.fit(demos, GaussianBasis(6))
    mean, cov = step_marginals(promp, 15)
    m_ref, v_ref = promp.marginals(linear_phase(15, dtype=F64))
    assert_close(mean, m_ref, rtol=1e-12, atol=1e-12)
    assert_close(cov.diagonal(dim1=-2, dim2=-1), v_ref, rtol=1e-10, atol=1e-12)
    full = trajectory_gaussian(promp, 15).covariance
    assert_close(cov[7, 0, 1], full[7 * 2, 7 * 2 + 1], rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------------- KL
def test_weight_kl_closed_form():
    g = torch.Generator().manual_seed(1)
    M = 6  # noqa: N806
    a0, a1 = torch.randn(2, M, M, generator=g, dtype=F64)
    s0 = a0 @ a0.T + 0.5 * torch.eye(M, dtype=F64)
    s1 = a1 @ a1.T + 0.5 * torch.eye(M, dtype=F64)
    mu0, mu1 = torch.randn(2, M, generator=g, dtype=F64)
    ref = torch.distributions.kl_divergence(
        torch.distributions.MultivariateNormal(mu1, s1),
        torch.distributions.MultivariateNormal(mu0, s0),
    )
    l0, l1 = torch.linalg.cholesky(s0), torch.linalg.cholesky(s1)
    assert_close(weight_kl(mu1, l1, mu0, l0), ref, rtol=1e-10, atol=1e-10)
    assert_close(weight_kl(mu0, l0, mu0, l0), torch.zeros((), dtype=F64), rtol=0, atol=1e-12)


# ---------------------------------------------------------------- algorithm
def test_no_obstacle_returns_the_demos_promp():
    demos = synthetic_demos()
    res = constrained_promp(demos, circle_sdf((100.0, 100.0), 1.0), CPMPConfig(**FAST))
    ref = ProMP.fit(demos, GaussianBasis(8))
    assert res.status == "converged"
    assert res.iterations == 1
    assert_close(res.kl, 0.0, rtol=0, atol=1e-12)
    assert_close(res.mu_w, ref.mu_w, rtol=1e-10, atol=1e-10)
    assert_close(res.sigma_w, ref.sigma_w, rtol=1e-8, atol=1e-10)
    assert_close(res.promp.sigma_y, ref.sigma_y, rtol=0, atol=0)
    d = trajectory_gaussian(ref, demos.shape[1])
    assert_close(res.distribution.mean, d.mean, rtol=1e-10, atol=1e-10)
    assert_close(res.distribution.covariance, d.covariance, rtol=1e-8, atol=1e-10)
    assert res.max_violation == 0.0
    assert float(res.probabilities.max()) < 1e-12


def test_obstacle_on_the_mean_path_is_avoided(obstacle_run):
    demos, sdf, res = obstacle_run
    T = demos.shape[1]  # noqa: N806
    alpha = res.config.alpha
    assert res.status == "converged"
    assert res.distribution.mean.shape == (T, 2)
    assert res.probabilities.shape == (T,)
    assert res.margins.shape == (T,)
    for key, values in res.history.items():
        assert values.shape == (res.iterations,), key
    # the demos' ProMP collides; the adapted one satisfies its unscented constraints
    p0 = collision_probability(res.demos_promp, sdf, T)
    assert float(p0.max()) > 0.3
    assert float(res.probabilities.max()) <= alpha * 1.05
    assert res.max_violation <= 1e-2
    # and the true per-step collision probability is small too
    p_mc = mc_step_probability(res.distribution, sdf, 100_000, seed=1)
    assert float(p_mc.max()) <= 10 * alpha
    assert math.isfinite(res.kl) and res.kl > 0.1


def test_result_kl_matches_the_closed_form(obstacle_run):
    _, _, res = obstacle_run
    d = res.demos_promp
    ref = weight_kl(
        res.mu_w,
        torch.linalg.cholesky(res.sigma_w),
        d.mu_w,
        torch.linalg.cholesky(d.sigma_w),
    )
    # the sigma_w_reg-regularised Sigma_w0 is ill conditioned: a relative round-off of 1e-6
    assert_close(torch.tensor(res.kl, dtype=F64), ref, rtol=1e-6, atol=1e-6)


def test_safety_radius_adds_clearance(obstacle_run):
    demos, sdf, res = obstacle_run
    T = demos.shape[1]  # noqa: N806
    res_r = constrained_promp(demos, sdf, CPMPConfig(**FAST), safety_radius=0.3)
    assert float(collision_probability(res_r.promp, sdf, T, safety_radius=0.3).max()) <= 1.05e-3
    assert res_r.kl > res.kl


def test_infeasible_when_everything_is_an_obstacle():
    demos = synthetic_demos(K=4, T=16)
    config = CPMPConfig(n_basis=6, outer_iterations=10, inner_iterations=20, rho_max=1e3)
    res = constrained_promp(demos, lambda p: p[..., 0] * 0.0 - 1.0, config)
    assert res.status == "infeasible"
    assert res.iterations < 10  # stopped once rho reached rho_max
    assert_close(res.history["rho"][-1], torch.tensor(1e3, dtype=F64), rtol=0, atol=0)
    assert res.max_violation > 1.0
    assert_close(res.probabilities, torch.ones(16, dtype=F64), rtol=0, atol=1e-12)


def test_float32_follows_the_input():
    demos = synthetic_demos(K=5, T=20, dtype=torch.float32)
    sdf = circle_sdf(demos.mean(0)[10].tolist(), 0.8)
    res = constrained_promp(demos, sdf, CPMPConfig(n_basis=6))
    assert res.mu_w.dtype == torch.float32
    assert res.distribution.covariance.dtype == torch.float32
    assert res.probabilities.dtype == torch.float32
    assert float(res.probabilities.max()) <= 2e-3


def test_fit_demos_promp_is_the_start(obstacle_run):
    demos, _, res = obstacle_run
    d_w = fit_demos_promp(demos, CPMPConfig(**FAST))
    assert_close(d_w.mu_w, res.demos_promp.mu_w, rtol=0, atol=0)
    assert_close(d_w.sigma_w, res.demos_promp.sigma_w, rtol=0, atol=0)
    assert_close(d_w.sigma_y, res.demos_promp.sigma_y, rtol=0, atol=0)
    with pytest.raises(UserInputError, match="cpmp\\.n_basis"):
        fit_demos_promp(demos, CPMPConfig(n_basis=1))


def test_callback_sees_every_iterate_and_changes_nothing(obstacle_run):
    demos, sdf, res = obstacle_run
    calls = []
    res_cb = constrained_promp(
        demos,
        sdf,
        CPMPConfig(**FAST),
        callback=lambda it, stats, q: calls.append((it, stats, q)),
        progress=True,
    )
    assert [c[0] for c in calls] == list(range(res.iterations))
    for it, stats, _ in calls:
        assert set(stats) == set(res.history)
        for key, value in stats.items():
            assert value == float(res.history[key][it]), key
    last = calls[-1][2]
    assert isinstance(last, TrajectoryGaussian) and last.mean.shape == (demos.shape[1], 2)
    assert_close(last.mean, res.distribution.mean, rtol=0, atol=0)
    assert_close(last.covariance, res.distribution.covariance, rtol=0, atol=0)
    # the same solve as without a callback (and without a progress bar)
    assert res_cb.status == res.status and res_cb.iterations == res.iterations
    assert_close(res_cb.mu_w, res.mu_w, rtol=0, atol=0)
    assert_close(res_cb.sigma_w, res.sigma_w, rtol=0, atol=0)
