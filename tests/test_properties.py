"""Property-based tests (hypothesis) of the Gaussian utilities, the merges and ProMP conditioning.

Every case is a random *well-posed* input: covariances A A^T / M + c I with c bounded away
from zero, so the properties must hold to round-off, in float32 and in float64. Hypothesis
draws the shapes, a seed for the tensors and the dtype; the tensors themselves come from a
`torch.Generator`, which keeps the cases small and shrinkable.

Closed forms used (seed eqs. 2.3, 2.16-2.19, 3.25):
- KL(p || p) = 0 and KL >= 0; KL and log-density agree with torch.distributions.
- A window of a window is a window; `windows` (batched) equals `window` one by one, and both
  pick the time-major entries t*D + d.
- Chain merge of the window marginals of any Gaussian has exactly those window marginals
  and is positive definite; the average merge (eq. 3.25) averages every entry over the
  windows containing it and is always positive definite after its repair.
- Conditioning w ~ N(mu, Sigma) on y = H w + e, e ~ N(0, R), gives for H w the posterior
  mean V (V + R)^-1 y + R (V + R)^-1 H mu and covariance (V^-1 + R^-1)^-1 with V = H Sigma H^T:
  the mean at the observed phase tends to y and its variance is below both the prior's and R.
"""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.distributions import MultivariateNormal
from torch.distributions import kl_divergence as torch_kl
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.distributions.linalg import is_positive_definite
from torch_demoopt.optim.merge import average_merge, chain_merge
from torch_demoopt.optim.windows import Windows
from torch_demoopt.promp import GaussianBasis, ProMP

# derandomize: the same examples on every run, so CI is reproducible; raise max_examples
# locally to search harder
PROPS = settings(max_examples=25, deadline=None, derandomize=True)
DTYPES = st.sampled_from([torch.float32, torch.float64])
SEEDS = st.integers(0, 2**31 - 1)

# round-off of these small problems (covariance eigenvalues in [0.1, ~5]); the chain merge
# inverts and re-inverts them, hence the loose float32 bound (~1e4 ulps)
TOL = {torch.float32: dict(rtol=2e-3, atol=2e-3), torch.float64: dict(rtol=1e-9, atol=1e-9)}


def random_cov(g: torch.Generator, m: int, dtype, batch=(), floor: float = 0.1) -> torch.Tensor:
    """(*batch, m, m) SPD covariance A A^T / m + floor * I (eigenvalues >= floor)."""
    a = torch.randn(*batch, m, m, generator=g, dtype=torch.float64)
    cov = a @ a.mT / m + floor * torch.eye(m, dtype=torch.float64)
    return cov.to(dtype)


def random_gaussian(g: torch.Generator, T: int, D: int, dtype, batch=()) -> TrajectoryGaussian:  # noqa: N803
    mean = torch.randn(*batch, T, D, generator=g, dtype=torch.float64).to(dtype)
    return TrajectoryGaussian(mean, random_cov(g, T * D, dtype, batch))


def finite(*tensors: torch.Tensor) -> bool:
    return all(bool(torch.isfinite(t).all()) for t in tensors)


# ------------------------------------------------------------------ Gaussian utilities
@PROPS
@given(T=st.integers(1, 6), D=st.integers(1, 3), seed=SEEDS, dtype=DTYPES)
def test_kl_of_a_gaussian_to_itself_is_zero(T, D, seed, dtype):  # noqa: N803
    p = random_gaussian(torch.Generator().manual_seed(seed), T, D, dtype)
    kl = p.kl(p)
    assert kl.dtype == dtype and finite(kl)
    # the trace term is M and cancels -M: what is left is round-off relative to M
    atol = 1e-4 if dtype == torch.float32 else 1e-10
    assert_close(kl, torch.zeros((), dtype=dtype), rtol=0, atol=atol)


@PROPS
@given(T=st.integers(1, 6), D=st.integers(1, 3), seed=SEEDS, dtype=DTYPES)
def test_kl_is_nonnegative_and_matches_torch(T, D, seed, dtype):  # noqa: N803
    g = torch.Generator().manual_seed(seed)
    p, q = random_gaussian(g, T, D, dtype), random_gaussian(g, T, D, dtype)
    kl = p.kl(q)
    assert finite(kl)
    ref = torch_kl(
        MultivariateNormal(p.flat_mean.double(), p.covariance.double()),
        MultivariateNormal(q.flat_mean.double(), q.covariance.double()),
    )
    assert float(kl) >= -TOL[dtype]["atol"]
    assert_close(kl.double(), ref, **{k: 10 * v for k, v in TOL[dtype].items()})


@PROPS
@given(
    T=st.integers(1, 6),
    D=st.integers(1, 3),
    n=st.integers(1, 5),
    W=st.integers(1, 3),
    seed=SEEDS,
    dtype=DTYPES,
)
def test_log_prob_matches_torch_multivariate_normal(T, D, n, W, seed, dtype):  # noqa: N803
    g = torch.Generator().manual_seed(seed)
    p = random_gaussian(g, T, D, dtype, batch=(W,))
    x = p.sample(n, g)  # (W, n, T, D)
    lp = p.log_prob(x)
    assert lp.shape == (W, n) and lp.dtype == dtype and finite(lp)
    ref = MultivariateNormal(p.flat_mean.double()[:, None], p.covariance.double()[:, None])
    ref_lp = ref.log_prob(x.double().reshape(W, n, T * D))
    assert_close(lp.double(), ref_lp, **{k: 10 * v for k, v in TOL[dtype].items()})


@st.composite
def nested_windows(draw):
    T = draw(st.integers(2, 8))  # noqa: N806
    length = draw(st.integers(1, T))
    start = draw(st.integers(0, T - length))
    sub_len = draw(st.integers(1, length))
    sub_start = draw(st.integers(0, length - sub_len))
    return T, start, length, sub_start, sub_len


@PROPS
@given(w=nested_windows(), D=st.integers(1, 3), seed=SEEDS, dtype=DTYPES)
def test_window_marginals_of_windows(w, D, seed, dtype):  # noqa: N803
    T, start, length, sub_start, sub_len = w  # noqa: N806
    p = random_gaussian(torch.Generator().manual_seed(seed), T, D, dtype)
    nested = p.window(start, length).window(sub_start, sub_len)
    direct = p.window(start + sub_start, sub_len)
    assert_close(nested.mean, direct.mean, rtol=0, atol=0)
    assert_close(nested.covariance, direct.covariance, rtol=0, atol=0)
    # independent index bookkeeping: time-major entries (t*D + d) of the steps of the window
    first = start + sub_start
    idx = [t * D + d for t in range(first, first + sub_len) for d in range(D)]
    assert_close(direct.covariance, p.covariance[idx][:, idx], rtol=0, atol=0)
    assert_close(direct.flat_mean, p.flat_mean[idx], rtol=0, atol=0)
    # the batched form equals the one-by-one form, for every start of this length
    starts = torch.arange(T - sub_len + 1)
    batched = p.windows(starts, sub_len)
    assert batched.batch_shape == (len(starts),)
    for i, s in enumerate(starts.tolist()):
        one = p.window(s, sub_len)
        assert_close(batched.mean[i], one.mean, rtol=0, atol=0)
        assert_close(batched.covariance[i], one.covariance, rtol=0, atol=0)


# ------------------------------------------------------------------------------ merges
@st.composite
def layouts(draw):
    """(T, D, Windows): any window size >= 2 and any stride the layout accepts."""
    T = draw(st.integers(2, 8))  # noqa: N806
    S = draw(st.integers(2, T))  # noqa: N806
    stride = draw(st.integers(1, S))
    D = draw(st.integers(1, 2))  # noqa: N806
    return T, D, Windows.build(T, S, stride)


@PROPS
@given(layout=layouts(), seed=SEEDS, dtype=DTYPES)
def test_chain_merge_of_window_marginals_reproduces_them_and_is_pd(layout, seed, dtype):
    T, D, w = layout  # noqa: N806
    p = random_gaussian(torch.Generator().manual_seed(seed), T, D, dtype)
    pw = p.windows(w.starts, w.size)
    merged, info = chain_merge(pw.flat_mean, pw.covariance, w, D)
    assert info.kind == "chain" and not info.repaired
    assert merged.mean.shape == (T, D) and merged.covariance.dtype == dtype
    assert finite(merged.mean, merged.covariance)
    assert bool(is_positive_definite(merged.covariance))
    mw = merged.windows(w.starts, w.size)
    assert_close(mw.flat_mean, pw.flat_mean, **TOL[dtype])
    assert_close(mw.covariance, pw.covariance, **TOL[dtype])


@PROPS
@given(layout=layouts(), seed=SEEDS, dtype=DTYPES, spread=st.sampled_from([0.01, 1.0, 100.0]))
def test_chain_merge_of_inconsistent_windows_is_pd(layout, seed, dtype, spread):
    T, D, w = layout  # noqa: N806
    g = torch.Generator().manual_seed(seed)
    m = w.size * D
    mean = (spread * torch.randn(w.W, m, generator=g, dtype=torch.float64)).to(dtype)
    cov = random_cov(g, m, dtype, (w.W,))
    merged, _ = chain_merge(mean, cov, w, D)
    assert finite(merged.mean, merged.covariance)
    assert bool(is_positive_definite(merged.covariance))


def average_by_loops(mean, cov, w: Windows, D: int):  # noqa: N803
    """Eq. 3.25 with explicit loops: the mean of each entry over the windows containing it."""
    M = w.T * D  # noqa: N806
    num_m, cnt_m = torch.zeros(M, dtype=torch.float64), torch.zeros(M, dtype=torch.float64)
    num_c, cnt_c = torch.zeros(M, M, dtype=torch.float64), torch.zeros(M, M, dtype=torch.float64)
    for i, s in enumerate(w.starts.tolist()):
        idx = list(range(s * D, (s + w.size) * D))
        num_m[idx] += mean[i].double()
        cnt_m[idx] += 1
        num_c[torch.tensor(idx)[:, None], torch.tensor(idx)[None]] += cov[i].double()
        cnt_c[torch.tensor(idx)[:, None], torch.tensor(idx)[None]] += 1
    return num_m / cnt_m, num_c / cnt_c.clamp_min(1)


@PROPS
@given(layout=layouts(), seed=SEEDS, dtype=DTYPES, spread=st.sampled_from([0.0, 1.0, 100.0]))
def test_average_merge_is_eq_3_25_and_always_pd(layout, seed, dtype, spread):
    T, D, w = layout  # noqa: N806
    g = torch.Generator().manual_seed(seed)
    m = w.size * D
    # windows that need not agree at all: independent means and covariances per window,
    # plus strongly correlated ones (near rank one) that make the average indefinite
    mean = (spread * torch.randn(w.W, m, generator=g, dtype=torch.float64)).to(dtype)
    u = torch.randn(w.W, m, 1, generator=g, dtype=torch.float64)
    cov = random_cov(g, m, torch.float64, (w.W,), floor=1e-3)
    cov = torch.where(torch.arange(w.W)[:, None, None] % 2 == 1, cov + 10 * u @ u.mT, cov)
    cov = cov.to(dtype)
    merged, info = average_merge(mean, cov, w, D)
    assert info.kind == "average"
    assert finite(merged.mean, merged.covariance)
    assert bool(is_positive_definite(merged.covariance)), "average merge is not PD after repair"
    ref_mean, ref_cov = average_by_loops(mean, cov, w, D)
    assert_close(merged.flat_mean.double(), ref_mean, **TOL[dtype])
    if not info.repaired:  # untouched: exactly eq. 3.25
        assert_close(merged.covariance.double(), ref_cov, **TOL[dtype])
    else:  # repaired: the raw average really was not PD
        assert not bool(is_positive_definite(ref_cov))


# ------------------------------------------------------------------- ProMP conditioning
@st.composite
def promps(draw):
    J = draw(st.integers(2, 6))  # noqa: N806
    D = draw(st.integers(1, 3))  # noqa: N806
    seed = draw(SEEDS)
    dtype = draw(DTYPES)
    g = torch.Generator().manual_seed(seed)
    mu_w = torch.randn(D * J, generator=g, dtype=torch.float64).to(dtype)
    sigma_w = random_cov(g, D * J, dtype)
    sigma_y = (0.01 * torch.rand(D, generator=g, dtype=torch.float64) + 1e-3).to(dtype)
    promp = ProMP(GaussianBasis(J), mu_w, sigma_w, sigma_y, D)
    z_obs = draw(st.floats(0.0, 1.0))
    y_obs = (3 * torch.randn(D, generator=g, dtype=torch.float64)).to(dtype)
    return promp, z_obs, y_obs


def psi_at(promp: ProMP, z: float):
    return promp.basis_matrix(torch.tensor([z], dtype=promp.dtype))  # (D, D*J)


@PROPS
@given(case=promps())
def test_conditioning_matches_the_closed_form_at_the_observed_phase(case):
    promp, z_obs, y_obs = case
    dtype = promp.dtype
    H = psi_at(promp, z_obs).double()  # noqa: N806
    V = H @ promp.sigma_w.double() @ H.T  # noqa: N806 - prior covariance of H w
    # "tiny" noise is tiny relative to the prior there: then |mean - y| <= rel |y - H mu|
    rel = 1e-4 if dtype == torch.float32 else 1e-8
    sigma_obs = rel * float(torch.linalg.eigvalsh(V)[0])
    post = promp.condition(z_obs, y_obs, sigma_obs=sigma_obs)
    assert post.mu_w.dtype == dtype and finite(post.mu_w, post.sigma_w)

    R = sigma_obs * torch.eye(promp.n_dofs, dtype=torch.float64)  # noqa: N806
    gain = torch.linalg.inv(V + R)
    prior_mean = H @ promp.mu_w.double()
    want_mean = V @ gain @ y_obs.double() + R @ gain @ prior_mean
    want_cov = torch.linalg.inv(torch.linalg.inv(V) + torch.linalg.inv(R))
    got_mean = H @ post.mu_w.double()
    got_cov = H @ post.sigma_w.double() @ H.T
    tol = dict(rtol=1e-3, atol=1e-3) if dtype == torch.float32 else dict(rtol=1e-7, atol=1e-8)
    assert_close(got_mean, want_mean, **tol)
    cov_atol = (1e-3 if dtype == torch.float32 else 1e-9) * float(V.diagonal().max())
    assert_close(got_cov, want_cov, rtol=0, atol=cov_atol)
    # the mean goes through the observation, the variance there collapses below sigma_obs
    miss = float((y_obs.double() - prior_mean).abs().max())
    assert_close(got_mean, y_obs.double(), rtol=0, atol=2 * rel * miss + tol["atol"])
    var_post, var_prior = got_cov.diagonal(), V.diagonal()
    assert bool((var_post <= var_prior).all())
    assert bool((var_post <= sigma_obs + tol["atol"] * float(var_prior.max())).all())


@PROPS
@given(case=promps(), T=st.integers(2, 12))
def test_conditioning_never_increases_the_marginal_variance(case, T):  # noqa: N803
    promp, z_obs, y_obs = case
    dtype = promp.dtype
    post = promp.condition(z_obs, y_obs, sigma_obs=1e-2)
    z = torch.linspace(0, 1, T, dtype=dtype)
    m0, v0 = promp.marginals(z)
    m1, v1 = post.marginals(z)
    assert m1.shape == (T, promp.n_dofs) and finite(m1, v1)
    slack = 1e-4 if dtype == torch.float32 else 1e-10
    assert bool((v1 <= v0 + slack * v0.abs().amax()).all())
    # sigma_y is kept: the posterior variance never falls below the observation noise sigma_y
    assert bool((v1 >= promp.sigma_y - slack).all())
    mean, cov = post.trajectory_distribution(z)
    rtol = 1e-4 if dtype == torch.float32 else 1e-10
    assert_close(mean, m1, rtol=rtol, atol=1e-5)
    assert_close(cov.diagonal().reshape(T, -1), v1, rtol=rtol, atol=1e-5)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_promp_from_optimised_like_gaussian_is_finite_in_both_dtypes(dtype):
    # from_gaussian of a smooth trajectory Gaussian, then conditioning on a new goal
    g = torch.Generator().manual_seed(0)
    T, D, J = 20, 2, 8  # noqa: N806
    f64 = torch.float64
    t = torch.linspace(0, 1, T, dtype=f64)
    k = torch.exp(-0.5 * (t[:, None] - t[None]).square() / 0.2**2) + 1e-4 * torch.eye(T, dtype=f64)
    cov = torch.kron(k, torch.eye(D, dtype=f64))
    noise = 0.01 * torch.randn(T, D, generator=g, dtype=f64)
    mean = torch.stack([torch.sin(3 * t), torch.cos(2 * t)], -1) + noise
    promp = ProMP.from_gaussian(mean.to(dtype), cov.to(dtype), GaussianBasis(J))
    goal = torch.tensor([0.5, -0.5], dtype=dtype)
    post = promp.condition(1.0, goal, sigma_obs=1e-4)
    z = torch.linspace(0, 1, T, dtype=dtype)
    m, v = post.marginals(z)
    assert m.dtype == dtype and finite(m, v, post.sigma_w)
    assert_close(m[-1], goal, rtol=0, atol=0.05)
