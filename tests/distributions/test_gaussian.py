"""TrajectoryGaussian: sampling, log-density, KL (eq. 2.3), windows, fitting d."""

import math
from types import SimpleNamespace

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.distributions.fit import (
    Regularization,
    fit_trajectory_gaussian,
    uncorrelated_start,
)
from torch_demoopt.distributions.gaussian import (
    TrajectoryGaussian,
    kl_divergence,
    weighted_moments,
)
from torch_demoopt.distributions.linalg import (
    masked_inverse,
    masked_log_prob,
    nearest_positive_definite,
)
from torch_demoopt.errors import UserInputError


def random_gaussian(T=6, D=2, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    m = T * D
    a = torch.randn(m, m, generator=g, dtype=dtype)
    cov = a @ a.T / m + 0.5 * torch.eye(m, dtype=dtype)
    return TrajectoryGaussian(torch.randn(T, D, generator=g, dtype=dtype), cov)


def test_log_prob_matches_torch_multivariate_normal():
    p = random_gaussian()
    x = p.sample(7, torch.Generator().manual_seed(1))
    ref = torch.distributions.MultivariateNormal(p.flat_mean, p.covariance).log_prob(
        x.reshape(7, -1)
    )
    assert_close(p.log_prob(x), ref, rtol=1e-10, atol=1e-10)


def test_mean_and_covariance_must_share_dtype():
    p = random_gaussian(T=3, D=2)
    with pytest.raises(UserInputError, match="give both the same dtype"):
        TrajectoryGaussian(p.mean.float(), p.covariance)


def test_log_prob_and_fit_name_a_wrong_layout():
    p = random_gaussian(T=6, D=2)
    x = p.sample(3, torch.Generator().manual_seed(0))  # (3, 6, 2)
    with pytest.raises(UserInputError, match=r"\(\.\.\., N, 6, 2\)"):
        p.log_prob(x.transpose(-1, -2))  # (3, 2, 6): same size, D first
    with pytest.raises(UserInputError, match="pass its .positions"):
        fit_trajectory_gaussian(SimpleNamespace(positions=x))
    with pytest.raises(UserInputError, match="floating point"):
        fit_trajectory_gaussian(torch.ones(3, 6, 2, dtype=torch.long))
    with pytest.warns(UserWarning, match=r"transpose them to \(K, T, D\)"):
        fit_trajectory_gaussian(x.transpose(-1, -2) + torch.randn(3, 2, 6, dtype=torch.float64))


def test_kl_closed_form_matches_torch_and_properties():
    p, q = random_gaussian(seed=0), random_gaussian(seed=1)
    ref = torch.distributions.kl_divergence(
        torch.distributions.MultivariateNormal(p.flat_mean, p.covariance),
        torch.distributions.MultivariateNormal(q.flat_mean, q.covariance),
    )
    assert_close(p.kl(q), ref, rtol=1e-10, atol=1e-10)
    assert_close(p.kl(p), torch.zeros((), dtype=torch.float64), atol=1e-10, rtol=0)
    assert float(p.kl(q)) > 0


def test_kl_broadcasts_a_batch_against_one_gaussian_and_refuses_mismatched_batches():
    ps = [random_gaussian(seed=s) for s in range(3)]
    q = random_gaussian(seed=7)
    mu0 = torch.stack([p.flat_mean for p in ps])  # (3, M)
    chol0 = torch.stack([torch.linalg.cholesky(p.covariance) for p in ps])  # (3, M, M)
    chol_q = torch.linalg.cholesky(q.covariance)  # (M, M): broadcast over the batch
    kl = kl_divergence(mu0, chol0, q.flat_mean, chol_q)
    assert kl.shape == (3,)
    assert_close(kl, torch.stack([p.kl(q) for p in ps]), rtol=1e-10, atol=1e-10)
    # and the other way round: one Gaussian against a batch
    assert_close(
        kl_divergence(q.flat_mean, chol_q, mu0, chol0),
        torch.stack([q.kl(p) for p in ps]),
        rtol=1e-10,
        atol=1e-10,
    )
    with pytest.raises(ValueError, match="do not broadcast"):
        kl_divergence(mu0, chol0, mu0[:2], chol0[:2])


def test_sampling_moments_and_generator_determinism():
    p = random_gaussian(T=3, D=2)
    x1 = p.sample(20000, torch.Generator().manual_seed(3))
    x2 = p.sample(20000, torch.Generator().manual_seed(3))
    assert x1.shape == (20000, 3, 2)
    assert torch.equal(x1, x2)
    flat = x1.reshape(20000, -1)
    assert_close(flat.mean(0), p.flat_mean, atol=0.05, rtol=0)
    assert_close(torch.cov(flat.T), p.covariance, atol=0.06, rtol=0)


def test_window_marginals_batched_equal_single():
    p = random_gaussian(T=8, D=2)
    starts = torch.tensor([0, 2, 5])
    batch = p.windows(starts, 3)
    assert batch.mean.shape == (3, 3, 2) and batch.covariance.shape == (3, 6, 6)
    for i, s in enumerate(starts.tolist()):
        single = p.window(s, 3)
        assert_close(batch.mean[i], single.mean)
        assert_close(batch.covariance[i], single.covariance)
    with pytest.raises(UserInputError):
        p.window(7, 3)


def test_weighted_moments_unbiased_normaliser():
    x = torch.randn(50, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    mean, cov = weighted_moments(x, torch.ones(50, dtype=torch.float64))
    assert_close(mean, x.mean(0))
    assert_close(cov, torch.cov(x.T))  # equal weights -> 1/(N-1)
    w = torch.rand(50, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    mean_w, cov_w = weighted_moments(x, 3.0 * w)  # scale-free
    v1, v2 = w.sum(), w.square().sum()
    ref = ((x - mean_w) * w[:, None]).T @ (x - mean_w) / (v1 - v2 / v1)
    assert_close(cov_w, ref)


def test_masked_helpers_match_sliced_computation():
    p = random_gaussian(T=4, D=1)
    mask = torch.tensor([True, False, True, True])
    idx = mask.nonzero().reshape(-1)
    sub = p.covariance[idx][:, idx]
    inv = masked_inverse(p.covariance, mask)
    assert_close(inv[idx][:, idx], torch.linalg.inv(sub))
    assert torch.all(inv[~mask] == 0)
    x = torch.randn(5, 4, dtype=torch.float64)
    ref = torch.distributions.MultivariateNormal(p.flat_mean[idx], sub).log_prob(x[:, idx])
    assert_close(masked_log_prob(x, p.flat_mean, p.covariance, mask), ref)
    empty = torch.zeros(4, dtype=torch.bool)
    assert torch.all(masked_log_prob(x, p.flat_mean, p.covariance, empty) == 0)


def test_nearest_positive_definite_repairs_and_keeps_pd():
    a = torch.tensor([[1.0, 2.0], [2.0, 1.0]], dtype=torch.float64)  # eigenvalues 3, -1
    fixed, changed = nearest_positive_definite(a)
    assert bool(changed)
    assert torch.linalg.eigvalsh(fixed).min() > 0
    good = torch.eye(2, dtype=torch.float64)
    same, changed = nearest_positive_definite(good)
    assert not bool(changed) and torch.equal(same, good)


@pytest.mark.parametrize("kind", ["smooth", "ridge"])
def test_fit_from_few_demos_is_positive_definite(kind):
    g = torch.Generator().manual_seed(0)
    demos = torch.randn(3, 20, 2, generator=g, dtype=torch.float64).cumsum(1)
    d = fit_trajectory_gaussian(demos, Regularization(kind=kind))
    assert_close(d.mean, demos.mean(0))
    assert torch.linalg.eigvalsh(d.covariance).min() > 0
    start = uncorrelated_start(d, zeta=0.1)
    off = start.covariance - torch.diag(start.covariance.diagonal())
    assert torch.all(off == 0)
    assert torch.all(start.covariance.diagonal() > d.covariance.diagonal())


def test_fit_handles_zero_variance_dof():
    demos = torch.zeros(4, 10, 2, dtype=torch.float64)
    demos[..., 0] = torch.randn(4, 10, dtype=torch.float64)
    d = fit_trajectory_gaussian(demos)
    assert torch.linalg.eigvalsh(d.covariance).min() > 0


@pytest.mark.parametrize(
    "reg",
    [
        Regularization(kind="bogus"),
        Regularization(kind="smooth", strength=1.5),
        Regularization(kind="ridge", strength=0.0),
        Regularization(jitter=float("nan")),
        Regularization(lengthscale=float("inf")),
    ],
)
def test_bad_regularisation_raises(reg):
    with pytest.raises(UserInputError):
        fit_trajectory_gaussian(torch.randn(3, 5, 1, dtype=torch.float64), reg)


def test_fit_rejects_one_demo_and_nan():
    with pytest.raises(UserInputError):
        fit_trajectory_gaussian(torch.randn(1, 5, 1))
    bad = torch.randn(3, 5, 1)
    bad[1, 2, 0] = math.nan
    with pytest.raises(UserInputError):
        fit_trajectory_gaussian(bad)


def test_float32_works():
    p = random_gaussian(dtype=torch.float32)
    x = p.sample(10, torch.Generator().manual_seed(0))
    assert x.dtype == torch.float32 and torch.isfinite(p.log_prob(x)).all()
    assert torch.isfinite(p.kl(random_gaussian(seed=2, dtype=torch.float32)))
