"""Tests for ProMP (seed eqs. 2.9-2.19): distribution, fitting, projection, conditioning,
sampling and persistence."""

import io

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.errors import UserInputError
from torch_demoopt.promp import (
    GaussianBasis,
    ProMP,
    VonMisesBasis,
    fit_weights,
    linear_phase,
    ridge_operator,
)

F64 = torch.float64


def random_spd(M, generator, dtype=F64, scale=1.0):
    A = torch.randn(M, M, generator=generator, dtype=dtype)
    return scale * (A @ A.T / M + 0.1 * torch.eye(M, dtype=dtype))


def make_promp(D=2, J=6, seed=0, block_diagonal=False, sigma_y=1e-3, dtype=F64, basis=None):
    g = torch.Generator().manual_seed(seed)
    basis = basis or GaussianBasis(J)
    J = basis.n_basis
    mu = torch.randn(D * J, generator=g, dtype=dtype)
    if block_diagonal:
        S = torch.block_diag(*[random_spd(J, g, dtype) for _ in range(D)])
    else:
        S = random_spd(D * J, g, dtype)
    return ProMP(basis, mu, S, sigma_y, D)


def psi_t(promp, z_t):
    """Independent per-step basis matrix (D, D*J): block_diag of phi(z_t) rows."""
    phi = promp.basis(z_t.reshape(1))  # (1, J)
    return torch.block_diag(*[phi for _ in range(promp.n_dofs)])


def information_form_posterior(promp, H, R, y):
    """Posterior by the information form, independent of the gain form of eqs. 2.17-2.19."""
    P0 = torch.linalg.inv(promp.sigma_w)
    Rinv = torch.linalg.inv(R)
    S = torch.linalg.inv(P0 + H.T @ Rinv @ H)
    mu = S @ (P0 @ promp.mu_w + H.T @ Rinv @ y)
    return mu, 0.5 * (S + S.T)


# ----------------------------------------------------------------- distribution


def test_basis_matrix_layout():
    p = make_promp(D=3, J=4)
    z = torch.tensor([0.0, 0.4, 1.0], dtype=F64)
    Psi = p.basis_matrix(z)
    assert Psi.shape == (3 * 3, 3 * 4)
    for t in range(3):
        assert_close(Psi[t * 3 : (t + 1) * 3], psi_t(p, z[t]), atol=0, rtol=0)
    Psv = p.basis_matrix(z, dz_dt=torch.tensor([1.0, 2.0, 3.0], dtype=F64))
    assert Psv.shape == (3 * 6, 12)
    dphi = p.basis.derivative(z)
    for t in range(3):
        assert_close(Psv[t * 6 : t * 6 + 3], psi_t(p, z[t]), atol=0, rtol=0)
        vel = torch.block_diag(*[dphi[t : t + 1] * (t + 1) for _ in range(3)])
        assert_close(Psv[t * 6 + 3 : t * 6 + 6], vel, atol=1e-14, rtol=0)


def test_trajectory_distribution_matches_per_step_formula():
    p = make_promp(D=2, J=5, sigma_y=torch.tensor([1e-2, 3e-2], dtype=F64))
    z = linear_phase(7)
    mean, cov = p.trajectory_distribution(z)
    assert mean.shape == (7, 2) and cov.shape == (14, 14)
    for t in range(7):
        Pt = psi_t(p, z[t])
        assert_close(mean[t], Pt @ p.mu_w, atol=1e-12, rtol=0)
        for s in range(7):
            block = Pt @ p.sigma_w @ psi_t(p, z[s]).T
            if s == t:
                block = block + torch.diag(p.sigma_y)
            assert_close(cov[t * 2 : t * 2 + 2, s * 2 : s * 2 + 2], block, atol=1e-12, rtol=0)
    m2, v2 = p.marginals(z)
    assert_close(m2, mean, atol=1e-12, rtol=0)
    assert_close(v2.reshape(-1), torch.diagonal(cov), atol=1e-12, rtol=0)


def test_velocities_match_finite_differences():
    p = make_promp(D=2, J=8)
    z = torch.linspace(0.05, 0.95, 9, dtype=F64)
    dz_dt = 0.5
    mean, cov = p.trajectory_distribution(z, dz_dt=dz_dt)
    assert mean.shape == (9, 4) and cov.shape == (36, 36)
    h = 1e-5
    m_plus, _ = p.trajectory_distribution(z + h)
    m_minus, _ = p.trajectory_distribution(z - h)
    assert_close(mean[:, :2], p.trajectory_distribution(z)[0], atol=1e-12, rtol=0)
    assert_close(mean[:, 2:], (m_plus - m_minus) / (2 * h) * dz_dt, atol=1e-6, rtol=1e-6)
    # velocity variance: no sigma_y, equals the variance of d/dt (Psi w)
    _, var = p.marginals(z, dz_dt=dz_dt)
    assert_close(var.reshape(-1), torch.diagonal(cov), atol=1e-12, rtol=0)
    Psv = p.basis_matrix(z, dz_dt=dz_dt)
    vel_rows = torch.arange(36).reshape(9, 4)[:, 2:].reshape(-1)
    expected = torch.diagonal(Psv[vel_rows] @ p.sigma_w @ Psv[vel_rows].T)
    assert_close(var[:, 2:].reshape(-1), expected, atol=1e-12, rtol=0)


def test_von_mises_promp_is_periodic():
    p = make_promp(D=2, basis=VonMisesBasis(7))
    z = linear_phase(10)
    m0, c0 = p.trajectory_distribution(z)
    m1, c1 = p.trajectory_distribution(z + 1.0)
    assert_close(m0, m1, atol=1e-10, rtol=0)
    assert_close(c0, c1, atol=1e-10, rtol=0)


# ----------------------------------------------------------------- fitting


def test_fit_weights_exact_in_span():
    g = torch.Generator().manual_seed(3)
    basis = GaussianBasis(5)
    z = linear_phase(40)
    w = torch.randn(6, 2, 5, generator=g, dtype=F64)  # (K, D, J)
    y = torch.einsum("tj,kdj->ktd", basis(z), w)
    assert_close(fit_weights(y, basis, ridge=0.0), w.reshape(6, 10), atol=1e-8, rtol=0)
    p = ProMP.fit(y, basis, ridge=0.0, sigma_w_reg=0.0)
    assert_close(p.mu_w, w.reshape(6, 10).mean(0), atol=1e-8, rtol=0)
    dw = w.reshape(6, 10) - w.reshape(6, 10).mean(0)
    assert_close(p.sigma_w, dw.T @ dw / 6, atol=1e-8, rtol=0)
    # residual is ~0, so sigma_y sits at its floor: 1e-8 x the DoF's data variance
    data_var = y.reshape(-1, 2).var(dim=0, correction=0)
    assert_close(p.sigma_y, 1e-8 * data_var, atol=0, rtol=1e-6)


def test_fit_recovers_known_promp():
    true = make_promp(D=2, J=6, seed=5, sigma_y=1e-4)
    z = linear_phase(50)
    K = 4000
    y = true.sample(K, z, generator=torch.Generator().manual_seed(11))
    fitted = ProMP.fit(y, true.basis, z=z)
    # fitted weights are w + A eps: their covariance is Sigma_w + sigma_y A A^T (closed form)
    A = ridge_operator(true.basis(z), 1e-6)
    S_exp = true.sigma_w + torch.block_diag(*[s * (A @ A.T) for s in true.sigma_y])
    se_mu = (torch.diagonal(S_exp) / K).sqrt()
    assert_close(fitted.mu_w, true.mu_w, atol=float(5 * se_mu.max()), rtol=0)
    d = torch.diagonal(S_exp)
    se_S = ((d[:, None] * d[None, :] + S_exp**2) / K).sqrt()
    assert_close(fitted.sigma_w, S_exp, atol=float(5 * se_S.max()), rtol=0)
    # E[residual^2] = sigma_y * tr((I-P)^T (I-P)) / T with P = Phi A
    Rm = torch.eye(50, dtype=F64) - true.basis(z) @ A
    assert_close(fitted.sigma_y, true.sigma_y * (Rm**2).sum() / 50, atol=0, rtol=0.03)


def test_fit_few_demos_regularised():
    g = torch.Generator().manual_seed(2)
    y = torch.randn(1, 30, 3, generator=g, dtype=F64)
    basis = GaussianBasis(8)
    with pytest.warns(UserWarning, match="one demonstration"):
        p = ProMP.fit(y, basis, sigma_w_reg=1e-4)
    # one demo: zero spread, so the ridge is scaled by mean(mu_w^2)
    assert_close(p.sigma_w, 1e-4 * (p.mu_w**2).mean() * torch.eye(24, dtype=F64))
    p2 = ProMP.fit(y.expand(3, 30, 3) + torch.randn(3, 30, 3, generator=g, dtype=F64), basis)
    L, info = torch.linalg.cholesky_ex(p2.sigma_w)
    assert int(info) == 0
    s = p2.sample(4, linear_phase(30), generator=g)
    assert s.shape == (4, 30, 3) and bool(torch.isfinite(s).all())


def test_fit_explicit_sigma_y_and_phase():
    y = torch.randn(4, 20, 2, generator=torch.Generator().manual_seed(0), dtype=F64)
    z = linear_phase(20) ** 2
    p = ProMP.fit(y, GaussianBasis(5), z=z, sigma_y=torch.tensor([0.1, 0.2], dtype=F64))
    assert_close(p.sigma_y, torch.tensor([0.1, 0.2], dtype=F64))
    assert_close(p.mu_w, fit_weights(y, GaussianBasis(5), z=z).mean(0), atol=1e-12, rtol=0)


# ----------------------------------------------------------------- projection


def test_from_gaussian_recovers_promp_exactly():
    true = make_promp(D=2, J=6, seed=7, sigma_y=torch.tensor([1e-3, 2e-3], dtype=F64))
    z = linear_phase(40)
    mean, cov = true.trajectory_distribution(z)
    noiseless = cov - torch.diag(true.sigma_y.repeat(40))
    p = ProMP.from_gaussian(mean, noiseless, true.basis, ridge=0.0, sigma_w_reg=0.0)
    assert_close(p.mu_w, true.mu_w, atol=1e-8, rtol=0)
    assert_close(p.sigma_w, true.sigma_w, atol=1e-8, rtol=0)
    # with the noise: Sigma_w + sigma_y A A^T, and sigma_y * mean_t diag((I-P)(I-P)^T)
    p = ProMP.from_gaussian(mean, cov, true.basis, ridge=0.0, sigma_w_reg=0.0)
    A = ridge_operator(true.basis(z), 0.0)
    S_exp = true.sigma_w + torch.block_diag(*[s * (A @ A.T) for s in true.sigma_y])
    assert_close(p.sigma_w, S_exp, atol=1e-8, rtol=0)
    Rm = torch.eye(40, dtype=F64) - true.basis(z) @ A
    assert_close(p.sigma_y, true.sigma_y * (Rm**2).sum() / 40, atol=1e-12, rtol=1e-8)


def smooth_gaussian(T, D, seed):
    """A trajectory Gaussian not in the ProMP family: squared-exponential kernel in time,
    correlated across DoFs, time-major."""
    g = torch.Generator().manual_seed(seed)
    t = linear_phase(T)
    K_t = torch.exp(-((t[:, None] - t[None, :]) ** 2) / (2 * 0.15**2))
    B = torch.randn(D, D, generator=g, dtype=F64)
    C_d = B @ B.T / D + 0.2 * torch.eye(D, dtype=F64)
    cov = torch.kron(K_t, C_d) + 1e-3 * torch.eye(T * D, dtype=F64)  # (t, d) time-major
    mean = torch.stack([torch.sin(3 * t + d) for d in range(D)], dim=1)
    return mean, cov


def test_from_gaussian_agrees_with_from_samples():
    T, D, N = 25, 2, 20000
    mean, cov = smooth_gaussian(T, D, seed=4)
    basis = GaussianBasis(7)
    proj = ProMP.from_gaussian(mean, cov, basis)
    g = torch.Generator().manual_seed(9)
    L = torch.linalg.cholesky(cov)
    samples = mean.reshape(-1) + torch.randn(N, T * D, generator=g, dtype=F64) @ L.T
    ml = ProMP.from_samples(samples.reshape(N, T, D), basis)
    se_mu = (torch.diagonal(proj.sigma_w) / N).sqrt()
    assert_close(ml.mu_w, proj.mu_w, atol=float(5 * se_mu.max()), rtol=0)
    d = torch.diagonal(proj.sigma_w)
    se_S = ((d[:, None] * d[None, :] + proj.sigma_w**2) / N).sqrt()
    assert_close(ml.sigma_w, proj.sigma_w, atol=float(5 * se_S.max()), rtol=0)
    assert_close(ml.sigma_y, proj.sigma_y, atol=0, rtol=0.05)
    # and the trajectory distributions agree
    m1, c1 = proj.trajectory_distribution(linear_phase(T))
    m2, c2 = ml.trajectory_distribution(linear_phase(T))
    d = torch.diagonal(c1)
    assert_close(m2.reshape(-1), m1.reshape(-1), atol=float(5 * (d / N).sqrt().max()), rtol=0)
    se_c = ((d[:, None] * d[None, :] + c1**2) / N).sqrt()
    assert_close(c2, c1, atol=float(5 * se_c.max()), rtol=0)


# ----------------------------------------------------------------- conditioning


def test_condition_hits_observation_and_variance_closed_form():
    p = make_promp(D=1, J=8, sigma_y=1e-3)
    z_obs = torch.tensor([0.6], dtype=F64)
    _, var0 = p.marginals(z_obs)
    prior = var0[0, 0] - p.sigma_y[0]  # noise-free prior variance of Psi w at z_obs
    for s in (1e-10, 1e-2):
        c = p.condition(0.6, torch.tensor([2.5], dtype=F64), sigma_obs=s)
        mean, var = c.marginals(z_obs)
        post = prior * s / (prior + s)
        assert_close(var[0, 0], post + p.sigma_y[0], atol=1e-12, rtol=1e-6)
        m_exp = p.marginals(z_obs)[0][0, 0] + prior / (prior + s) * (
            2.5 - p.marginals(z_obs)[0][0, 0]
        )
        assert_close(mean[0, 0], m_exp, atol=1e-9, rtol=0)
    c = p.condition(0.6, torch.tensor([2.5], dtype=F64), sigma_obs=1e-10)
    mean, var = c.marginals(z_obs)
    assert_close(mean, torch.tensor([[2.5]], dtype=F64), atol=1e-6, rtol=0)
    assert_close(var, p.sigma_y[None] + 1e-10, atol=1e-9, rtol=0)


def test_condition_matches_information_form():
    p = make_promp(D=3, J=5, seed=1)
    z_obs = torch.tensor([0.2, 0.9], dtype=F64)
    y = torch.tensor([[0.5, -1.0, 2.0], [1.0, 0.0, -0.5]], dtype=F64)
    s = torch.tensor([[0.01, 0.02, 0.03], [0.04, 0.05, 0.06]], dtype=F64)
    c = p.condition(z_obs, y, s)
    H = torch.cat([psi_t(p, z_obs[0]), psi_t(p, z_obs[1])])
    mu, S = information_form_posterior(p, H, torch.diag(s.reshape(-1)), y.reshape(-1))
    assert_close(c.mu_w, mu, atol=1e-9, rtol=1e-7)
    assert_close(c.sigma_w, S, atol=1e-9, rtol=1e-7)
    assert_close(c.sigma_w, c.sigma_w.T, atol=0, rtol=0)
    # the original is untouched, the result keeps basis and sigma_y
    assert c is not p and c.basis is p.basis
    assert_close(c.sigma_y, p.sigma_y)
    assert not torch.allclose(p.mu_w, c.mu_w)


def test_condition_subset_of_dofs():
    p = make_promp(D=3, J=5, seed=2)
    y = torch.tensor([0.3, -0.7], dtype=F64)
    c = p.condition(1.0, y, sigma_obs=torch.tensor([1e-3, 2e-3], dtype=F64), dofs=[0, 2])
    H = psi_t(p, torch.tensor(1.0, dtype=F64))[[0, 2]]
    mu, S = information_form_posterior(p, H, torch.diag(torch.tensor([1e-3, 2e-3], dtype=F64)), y)
    assert_close(c.mu_w, mu, atol=1e-9, rtol=1e-7)
    assert_close(c.sigma_w, S, atol=1e-9, rtol=1e-7)
    # DoF order in `dofs` follows y_obs
    c2 = p.condition(1.0, y.flip(0), sigma_obs=torch.tensor([2e-3, 1e-3], dtype=F64), dofs=[2, 0])
    assert_close(c2.mu_w, c.mu_w, atol=1e-12, rtol=0)
    assert_close(c2.sigma_w, c.sigma_w, atol=1e-12, rtol=0)
    # a single int DoF
    c3 = p.condition(0.5, torch.tensor([1.0], dtype=F64), 1e-4, dofs=1)
    H = psi_t(p, torch.tensor(0.5, dtype=F64))[[1]]
    mu, S = information_form_posterior(
        p, H, torch.tensor([[1e-4]], dtype=F64), torch.ones(1, dtype=F64)
    )
    assert_close(c3.mu_w, mu, atol=1e-9, rtol=1e-7)


def test_condition_uncorrelated_dofs_leave_others_unchanged():
    p = make_promp(D=3, J=6, seed=3, block_diagonal=True)
    J = 6
    c = p.condition(0.7, torch.tensor([4.0], dtype=F64), 1e-6, dofs=[1])
    z = linear_phase(20)
    m0, v0 = p.marginals(z)
    m1, v1 = c.marginals(z)
    others = [0, 2]
    assert_close(m1[:, others], m0[:, others], atol=1e-12, rtol=0)
    assert_close(v1[:, others], v0[:, others], atol=1e-12, rtol=0)
    keep = torch.cat([torch.arange(0, J), torch.arange(2 * J, 3 * J)])
    assert_close(c.sigma_w[keep][:, keep], p.sigma_w[keep][:, keep], atol=1e-12, rtol=0)
    # ... while the conditioned DoF passes the via-point, with no correlation created
    m_obs, _ = c.marginals(torch.tensor([0.7], dtype=F64))
    assert_close(m_obs[0, 1], torch.tensor(4.0, dtype=F64), atol=1e-4, rtol=0)
    assert_close(
        c.sigma_w[J : 2 * J][:, keep], torch.zeros(J, 2 * J, dtype=F64), atol=1e-12, rtol=0
    )


def test_two_observations_at_once_equal_sequential():
    p = make_promp(D=2, J=7, seed=4)
    z = torch.tensor([0.25, 0.8], dtype=F64)
    y = torch.tensor([[1.0, -1.0], [0.5, 2.0]], dtype=F64)
    s = torch.tensor([[1e-3, 2e-3], [3e-3, 4e-3]], dtype=F64)
    both = p.condition(z, y, s)
    seq = p.condition(z[0], y[0], s[0]).condition(z[1], y[1], s[1])
    assert_close(both.mu_w, seq.mu_w, atol=1e-9, rtol=1e-7)
    assert_close(both.sigma_w, seq.sigma_w, atol=1e-9, rtol=1e-7)
    # full per-observation covariances equal the diagonal form
    full = p.condition(z, y, torch.diag_embed(s))
    assert_close(full.mu_w, both.mu_w, atol=1e-12, rtol=0)
    assert_close(full.sigma_w, both.sigma_w, atol=1e-12, rtol=0)


def test_condition_with_full_observation_covariance():
    p = make_promp(D=2, J=5, seed=6)
    R = torch.tensor([[2e-3, 1e-3], [1e-3, 3e-3]], dtype=F64)
    y = torch.tensor([0.1, 0.2], dtype=F64)
    c = p.condition(0.4, y, R[None])
    mu, S = information_form_posterior(p, psi_t(p, torch.tensor(0.4, dtype=F64)), R, y)
    assert_close(c.mu_w, mu, atol=1e-9, rtol=1e-7)
    assert_close(c.sigma_w, S, atol=1e-9, rtol=1e-7)


def test_condition_singular_prior_and_tiny_noise_stays_psd():
    # few demos: Sigma_w nearly singular; a hard via-point must still give a PSD posterior
    g = torch.Generator().manual_seed(8)
    y = torch.randn(3, 40, 2, generator=g, dtype=F64).cumsum(1) * 0.1
    p = ProMP.fit(y, GaussianBasis(10))
    c = p.condition([0.0, 1.0], torch.zeros(2, 2, dtype=F64), 1e-12)
    evals = torch.linalg.eigvalsh(c.sigma_w)
    assert float(evals.min()) >= -1e-10 * float(evals.max())
    m, _ = c.marginals(torch.tensor([0.0, 1.0], dtype=F64))
    assert_close(m, torch.zeros(2, 2, dtype=F64), atol=1e-5, rtol=0)
    s = c.sample(5, linear_phase(40), generator=g, noise=False)
    assert_close(s[:, [0, -1]], torch.zeros(5, 2, 2, dtype=F64), atol=1e-4, rtol=0)


# ----------------------------------------------------------------- sampling


def test_sample_statistics_and_determinism():
    p = make_promp(D=2, J=5, seed=10, sigma_y=1e-2)
    z = linear_phase(12)
    N = 20000
    s = p.sample(N, z, generator=torch.Generator().manual_seed(0))
    assert s.shape == (N, 12, 2)
    again = p.sample(N, z, generator=torch.Generator().manual_seed(0))
    assert_close(s, again, atol=0, rtol=0)
    mean, cov = p.trajectory_distribution(z)
    flat = s.reshape(N, -1)
    se = (torch.diagonal(cov) / N).sqrt()
    assert_close(flat.mean(0), mean.reshape(-1), atol=float(5 * se.max()), rtol=0)
    d = torch.diagonal(cov)
    se_c = ((d[:, None] * d[None, :] + cov**2) / N).sqrt()
    assert_close(torch.cov(flat.T, correction=0), cov, atol=float(5 * se_c.max()), rtol=0)


def test_sample_without_noise_lies_in_span():
    p = make_promp(D=2, J=5, seed=11, sigma_y=1.0)
    z = linear_phase(30)
    s = p.sample(7, z, generator=torch.Generator().manual_seed(1), noise=False)
    w = fit_weights(s, p.basis, z=z, ridge=0.0)
    recon = torch.einsum("tj,kdj->ktd", p.basis(z), w.reshape(7, 2, 5))
    assert_close(recon, s, atol=1e-9, rtol=0)


# ----------------------------------------------------------------- persistence


def _assert_same(a, b):
    assert a.basis == b.basis and a.n_dofs == b.n_dofs
    for x, y in ((a.mu_w, b.mu_w), (a.sigma_w, b.sigma_w), (a.sigma_y, b.sigma_y)):
        assert_close(x, y, atol=0, rtol=0)


@pytest.mark.parametrize("basis", [GaussianBasis(5, width=0.03), VonMisesBasis(4)], ids=repr)
def test_state_dict_round_trip_weights_only(basis, tmp_path):
    p = make_promp(D=2, basis=basis, sigma_y=torch.tensor([1e-3, 5e-3], dtype=F64))
    buf = io.BytesIO()
    torch.save(p.state_dict(), buf)
    buf.seek(0)
    d = torch.load(buf, weights_only=True)
    _assert_same(ProMP.from_state_dict(d), p)
    path = tmp_path / "promp.pt"
    p.save(path)
    _assert_same(ProMP.load(path), p)
    _assert_same(ProMP.from_state_dict(torch.load(path, weights_only=True)), p)


def test_load_errors(tmp_path):
    with pytest.raises(UserInputError, match="not found"):
        ProMP.load(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    torch.save({"format": "something else"}, bad)
    with pytest.raises(UserInputError, match="not a ProMP state dict"):
        ProMP.load(bad)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(UserInputError, match="could not read"):
        ProMP.load(junk)
    sd = make_promp().state_dict()
    del sd["sigma_w"]
    with pytest.raises(UserInputError, match="lacks keys"):
        ProMP.from_state_dict(sd)


# ----------------------------------------------------------------- float32


def test_float32_pipeline_matches_float64():
    g = torch.Generator().manual_seed(12)
    t = linear_phase(40)
    base = torch.stack([torch.sin(2 * t), torch.cos(3 * t)], dim=1)
    y64 = base + 0.1 * torch.randn(30, 1, 2, generator=g, dtype=F64) * t[:, None]
    y64 = y64 + 1e-3 * torch.randn(30, 40, 2, generator=g, dtype=F64)
    basis = GaussianBasis(10)
    p64 = ProMP.fit(y64, basis)
    p32 = ProMP.fit(y64.float(), basis)
    assert p32.dtype == torch.float32 and p32.sigma_w.dtype == torch.float32
    assert_close(p32.mu_w, p64.mu_w.float(), atol=2e-4, rtol=1e-3)
    m64, c64 = p64.trajectory_distribution(t)
    m32, c32 = p32.trajectory_distribution(t.float())
    assert m32.dtype == torch.float32 and c32.dtype == torch.float32
    assert_close(m32, m64.float(), atol=1e-4, rtol=0)
    assert_close(c32, c64.float(), atol=1e-5, rtol=1e-3)
    obs = torch.tensor([0.2, 0.9])
    c64_ = p64.condition(1.0, obs.double(), 1e-6)
    c32_ = p32.condition(1.0, obs, 1e-6)
    mm64, vv64 = c64_.marginals(t)
    mm32, vv32 = c32_.marginals(t.float())
    assert_close(mm32, mm64.float(), atol=1e-3, rtol=0)
    assert_close(vv32, vv64.float(), atol=1e-5, rtol=0.05)
    s = c32_.sample(3, t.float(), generator=g)
    assert s.dtype == torch.float32 and bool(torch.isfinite(s).all())
    proj = ProMP.from_gaussian(m32, c32, basis)
    assert proj.dtype == torch.float32
    assert_close(proj.mu_w, p32.mu_w, atol=1e-3, rtol=0)
    assert p64.to(dtype=torch.float32).dtype == torch.float32


# ----------------------------------------------------------------- validation


def test_constructor_validation():
    basis = GaussianBasis(3)
    mu, S = torch.zeros(6, dtype=F64), torch.eye(6, dtype=F64)
    ProMP(basis, mu, S, 1e-3, 2)  # fine
    cases = [
        (dict(mu_w=torch.zeros(5, dtype=F64)), r"mu_w must have shape"),
        (dict(mu_w=torch.tensor([0, 0, 0, 0, 0, float("nan")], dtype=F64)), "NaN or inf"),
        (dict(sigma_w=torch.eye(5, dtype=F64)), "sigma_w must have shape"),
        (dict(sigma_w=S + torch.triu(torch.ones(6, 6, dtype=F64), 1)), "not symmetric"),
        (dict(sigma_w=-S), "positive semi-definite"),
        (dict(sigma_w=S * float("inf")), "NaN or inf"),
        (dict(sigma_y=0.0), "must be finite and > 0"),
        (dict(sigma_y=torch.tensor([1e-3, -1.0], dtype=F64)), "must be finite and > 0"),
        (dict(sigma_y=torch.ones(3, dtype=F64)), "sigma_y must be a float or have shape"),
        (dict(n_dofs=0), "n_dofs"),
        (dict(basis="gaussian"), "basis must be"),
    ]
    for override, msg in cases:
        kw = dict(basis=basis, mu_w=mu, sigma_w=S, sigma_y=1e-3, n_dofs=2) | override
        with pytest.raises(UserInputError, match=msg):
            ProMP(**kw)


def test_fit_and_projection_validation():
    basis = GaussianBasis(4)
    good = torch.zeros(3, 10, 2, dtype=F64)
    with pytest.raises(UserInputError, match=r"\(K, T, D\)"):
        ProMP.fit(torch.zeros(10, 2), basis)
    bad = good.clone()
    bad[2, 5, 1] = float("nan")
    with pytest.raises(UserInputError, match="demonstration 2"):
        ProMP.fit(bad, basis)
    with pytest.raises(UserInputError, match="one phase per time step"):
        ProMP.fit(good, basis, z=linear_phase(9))
    with pytest.raises(UserInputError, match="ridge"):
        ProMP.fit(good, basis, ridge=-1.0)
    with pytest.raises(UserInputError, match="singular"):
        ProMP.fit(torch.zeros(2, 3, 1, dtype=F64), GaussianBasis(6), ridge=0.0)
    with pytest.raises(UserInputError, match="sigma_y"):
        ProMP.fit(good, basis, sigma_y=-1.0)
    mean, cov = torch.zeros(10, 2, dtype=F64), torch.eye(20, dtype=F64)
    ProMP.from_gaussian(mean, cov, basis)  # fine
    with pytest.raises(UserInputError, match=r"\(T\*D, T\*D\)"):
        ProMP.from_gaussian(mean, torch.eye(10, dtype=F64), basis)
    with pytest.raises(UserInputError, match="not symmetric"):
        ProMP.from_gaussian(mean, cov + torch.triu(torch.ones(20, 20, dtype=F64), 1), basis)
    with pytest.raises(UserInputError, match=r"mean must have shape \(T, D\)"):
        ProMP.from_gaussian(torch.zeros(10, dtype=F64), cov, basis)


def test_condition_validation():
    p = make_promp(D=3, J=4)
    y = torch.zeros(3, dtype=F64)
    cases = [
        (dict(y_obs=torch.zeros(2, dtype=F64)), r"y_obs must have shape"),
        (dict(z_obs=[0.1, 0.2]), r"y_obs must have shape \(O, D_obs\) = \(2, 3\)"),
        (dict(y_obs=torch.tensor([0.0, float("nan"), 0.0], dtype=F64)), "NaN or inf"),
        (dict(z_obs=float("inf")), "NaN or inf"),
        (dict(sigma_obs=0.0), "must be > 0"),
        (dict(sigma_obs=torch.tensor([1e-3, -1e-3, 1e-3], dtype=F64)), "must be > 0"),
        (dict(sigma_obs=torch.ones(4, dtype=F64)), "sigma_obs must be a float"),
        (dict(sigma_obs=-torch.eye(3, dtype=F64)[None]), "positive definite"),
        (dict(dofs=[0, 3], y_obs=torch.zeros(2, dtype=F64)), "out of range"),
        (dict(dofs=[1, 1], y_obs=torch.zeros(2, dtype=F64)), "without repeats"),
        (dict(dofs=[], y_obs=torch.zeros(0, dtype=F64)), "non-empty"),
        (dict(z_obs=40.0), r"outside \[0, 1\].*z = t / \(T - 1\)"),  # a step, not a phase
        (dict(z_obs=-0.1), r"outside \[0, 1\]"),
    ]
    for override, msg in cases:
        kw = dict(z_obs=0.5, y_obs=y, sigma_obs=1e-3) | override
        with pytest.raises(UserInputError, match=msg):
            p.condition(**kw)
    with pytest.raises(UserInputError, match=r"outside \[0, 1\]"):
        p.marginals(torch.tensor([2.0], dtype=F64))
    p.condition(z_obs=1.0, y_obs=y, sigma_obs=1e-3)  # both ends are phases
    p.condition(z_obs=0.0, y_obs=y, sigma_obs=1e-3)
    with pytest.raises(UserInputError, match="non-negative int"):
        p.sample(-1, linear_phase(5))
    with pytest.raises(UserInputError, match=r"dz_dt must be a float or have shape"):
        p.trajectory_distribution(linear_phase(5), dz_dt=torch.ones(4, dtype=F64))
