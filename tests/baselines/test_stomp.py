import math

import pytest
import torch

from torch_demoopt.baselines import (
    StompConfig,
    cost_to_go_probabilities,
    finite_difference_matrix,
    noise_covariance,
    precision_matrix,
    sample_noise,
    smoothing_matrix,
    step_costs,
    stomp,
    trajectory_metrics,
)
from torch_demoopt.costs import ObstacleReward
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.metrics import mean_squared_jerk
from torch_demoopt.scene import Circle, Scene

F64 = dict(dtype=torch.float64)


# ------------------------------------------------------------------ helpers
def second_difference_by_loop(x):
    """(T, D) -> (T, D): x_{t-1} - 2 x_t + x_{t+1}, held at the start before 0, goal after T-1."""
    T = x.shape[0]  # noqa: N806
    out = torch.zeros_like(x)
    for t in range(T):
        prev = x[max(t - 1, 0)]
        nxt = x[min(t + 1, T - 1)]
        out[t] = prev - 2 * x[t] + nxt
    return out


def independent_A(T):  # noqa: N802
    """Finite-difference matrix from unit perturbations of the interior steps."""
    cols = []
    for j in range(T - 2):
        x = torch.zeros(T, 1, **F64)
        x[j + 1, 0] = 1.0
        cols.append(second_difference_by_loop(x)[:, 0])
    return torch.stack(cols, 1)  # (T, T-2)


def toy_problem(T=30, dtype=torch.float64):  # noqa: N803
    """Straight line (0,0) -> (10,0), unit variance demos, circle r=1.5 at (5, 0.2)."""
    s = torch.linspace(0, 1, T, dtype=dtype)
    mean = torch.stack([10 * s, torch.zeros_like(s)], -1)  # (T, 2)
    demos = TrajectoryGaussian(mean, torch.eye(2 * T, dtype=dtype))
    scene = Scene([Circle((5.0, 0.2), 1.5)], 2, 0.5)
    return demos, scene, ObstacleReward(scene.analytic_sdf, 0.5, 100.0)


def total_cost(x, reward_fn, demos, w):
    q, c = step_costs(x[None], reward_fn, demos.variance.mean(0).sqrt(), w)
    return float(q.sum() + c.sum())


# ----------------------------------------------------------------- matrices
@pytest.mark.parametrize("T", [3, 4, 7, 41])
def test_precision_is_the_finite_difference_one(T):  # noqa: N803
    a = independent_A(T)
    torch.testing.assert_close(finite_difference_matrix(T), a, rtol=0, atol=0)
    torch.testing.assert_close(precision_matrix(T), a.T @ a, rtol=0, atol=1e-12)


def test_precision_closed_form_pentadiagonal():
    T, n = 12, 10  # noqa: N806
    want = torch.zeros(n, n, **F64)
    for i in range(n):
        for j in range(n):
            want[i, j] = {0: 6.0, 1: -4.0, 2: 1.0}.get(abs(i - j), 0.0)
    torch.testing.assert_close(precision_matrix(T), want, rtol=0, atol=1e-12)


def test_smoothness_cost_is_half_theta_R_theta():
    T, D, w = 9, 2, 0.7  # noqa: N806
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, T, D, generator=g, **F64)
    x[:, 0] = 0.0
    x[:, -1] = 0.0  # zero ends: no boundary terms
    scale = torch.tensor([1.0, 2.0], **F64)
    _, c = step_costs(x, lambda y: y.new_zeros(y.shape[:-1]), scale, w)
    r = precision_matrix(T)
    theta = x[:, 1:-1] / scale  # (3, n, D)
    want = 0.5 * w * torch.einsum("kid,ij,kjd->k", theta, r, theta)
    torch.testing.assert_close(c.sum(-1), want, rtol=1e-12, atol=1e-12)


def test_noise_covariance_and_smoothing_matrix():
    T, n = 15, 13  # noqa: N806
    cov = noise_covariance(T)
    r_inv = torch.linalg.inv(precision_matrix(T))
    # cov R is a multiple of the identity: the covariance is the inverse precision, rescaled
    eye = torch.eye(n, **F64)
    torch.testing.assert_close(
        cov @ precision_matrix(T), eye / r_inv.diagonal().max(), rtol=0, atol=1e-9
    )
    torch.testing.assert_close(cov, r_inv / r_inv.diagonal().max(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(cov.diagonal().max(), torch.tensor(1.0, **F64))
    torch.testing.assert_close(noise_covariance(T, "uncorrelated"), torch.eye(n, **F64))
    m = smoothing_matrix(T)
    torch.testing.assert_close(m.amax(0), torch.full((n,), 1.0 / n, **F64), rtol=1e-12, atol=0)
    torch.testing.assert_close(m * r_inv.amax(0) * n, r_inv, rtol=1e-10, atol=1e-12)


def test_sampled_noise_has_the_covariance_and_is_smooth():
    T, n_samples = 25, 20000  # noqa: N806
    std = torch.tensor([2.0, 0.5], **F64)
    g = torch.Generator().manual_seed(1)
    eps = sample_noise(n_samples, T, std, "correlated", g)  # (N, T, 2)
    assert eps.shape == (n_samples, T, 2)
    torch.testing.assert_close(eps[:, [0, -1]], torch.zeros(n_samples, 2, 2, **F64))
    cov = noise_covariance(T)
    emp = eps[:, 1:-1, 0].T @ eps[:, 1:-1, 0] / n_samples / 4.0
    torch.testing.assert_close(emp, cov, rtol=0, atol=0.05)
    # largest standard deviation = std
    torch.testing.assert_close(eps.std(0).amax(0), std, rtol=0.03, atol=0)

    # white noise with the same per-step variance
    white = torch.randn(n_samples, T - 2, 2, generator=g, **F64) * (
        cov.diagonal()[:, None].sqrt() * std
    )
    sd_corr = (eps[:, 2:] - 2 * eps[:, 1:-1] + eps[:, :-2])[:, 1:-1].square().mean()
    pad = torch.nn.functional.pad(white, (0, 0, 1, 1))
    sd_white = (pad[:, 2:] - 2 * pad[:, 1:-1] + pad[:, :-2])[:, 1:-1].square().mean()
    assert float(sd_corr) < 0.02 * float(sd_white), (float(sd_corr), float(sd_white))
    # and the closed form E||A eps||^2 = c tr(A R^-1 A^T) = c n for eps ~ c R^-1 (per unit std)
    a = finite_difference_matrix(T)
    acc = torch.einsum("ij,njd->nid", a, eps[:, 1:-1]) / std
    c = 1.0 / torch.linalg.inv(precision_matrix(T)).diagonal().max()
    torch.testing.assert_close(acc.square().sum(1).mean(), c * (T - 2), rtol=0.05, atol=0)


def test_uncorrelated_noise_is_white():
    g = torch.Generator().manual_seed(2)
    eps = sample_noise(20000, 8, torch.tensor([3.0], **F64), "uncorrelated", g)[:, 1:-1, 0]
    torch.testing.assert_close(eps.T @ eps / 20000, 9.0 * torch.eye(6, **F64), rtol=0, atol=0.3)


# ------------------------------------------------------------------ weights
def test_cost_to_go_probabilities_against_hand_computation():
    costs = torch.tensor([[1.0, 2.0, 0.0], [0.0, 0.0, 3.0], [2.0, 2.0, 1.0]], **F64)
    h = 10.0
    s = torch.tensor([[3.0, 2.0, 0.0], [3.0, 3.0, 3.0], [5.0, 3.0, 1.0]], **F64)
    want = torch.empty(3, 3, **F64)
    for i in range(3):
        col = s[:, i]
        e = torch.exp(-h * (col - col.min()) / (col.max() - col.min()))
        want[:, i] = e / e.sum()
    torch.testing.assert_close(cost_to_go_probabilities(costs, h), want, rtol=1e-12, atol=1e-14)


def test_cost_to_go_probabilities_equal_costs_are_uniform():
    p = cost_to_go_probabilities(torch.full((4, 5), 2.5, **F64), 10.0)
    torch.testing.assert_close(p, torch.full((4, 5), 0.25, **F64))


# ---------------------------------------------------------------- algorithm
def test_stomp_reduces_cost_on_toy_problem():
    demos, scene, reward = toy_problem()
    cfg = StompConfig(iterations=30, tol=0.0)
    res = stomp(demos, reward, cfg, torch.Generator().manual_seed(0))
    assert res.trajectory.shape == (30, 2) and res.iterations == 30
    assert set(res.history) >= {"cost/total", "cost/obstacle", "cost/smoothness"}
    assert res.history["cost/total"].shape == (30,)
    c0 = total_cost(res.initial, reward, demos, cfg.smoothness_weight)
    c1 = total_cost(res.trajectory, reward, demos, cfg.smoothness_weight)
    torch.testing.assert_close(torch.tensor(c1, **F64), res.history["cost/total"][-1])
    assert c0 > 1000.0  # the straight line runs through the obstacle
    assert c1 < 0.01 * c0, (c0, c1)
    m = res.metrics(demos, scene.analytic_sdf)
    assert m["collision_free"] == 1.0
    # start and goal never move
    torch.testing.assert_close(res.trajectory[[0, -1]], demos.mean[[0, -1]], rtol=0, atol=0)


def test_uncorrelated_noise_gives_rougher_trajectories():
    demos, _, reward = toy_problem()
    jerks = {}
    for noise in ("correlated", "uncorrelated"):
        cfg = StompConfig(iterations=30, noise=noise, tol=0.0)
        res = stomp(demos, reward, cfg, torch.Generator().manual_seed(3))
        jerks[noise] = float(mean_squared_jerk(res.trajectory[None]))
    assert jerks["uncorrelated"] > 100.0 * jerks["correlated"], jerks


def test_joint_limits_are_respected_by_clipping():
    demos, _, reward = toy_problem()
    lower, upper = [-1.0, -0.2], [11.0, 3.0]
    seen = {"max_violation": 0.0}

    def check(it, stats, x):
        lo = torch.tensor(lower, **F64)
        hi = torch.tensor(upper, **F64)
        v = torch.maximum(lo - x, x - hi).clamp(min=0).amax()
        seen["max_violation"] = max(seen["max_violation"], float(v))

    cfg = StompConfig(iterations=30, lower=lower, upper=upper, tol=0.0, reuse=3)
    res = stomp(demos, reward, cfg, torch.Generator().manual_seed(0), callback=check)
    assert seen["max_violation"] == 0.0
    assert float(res.trajectory[:, 1].min()) >= -0.2 and float(res.trajectory[:, 1].max()) <= 3.0
    # the limit binds: without it the rollouts leave the box
    seen["max_violation"] = 0.0
    stomp(
        demos, reward, StompConfig(iterations=5), torch.Generator().manual_seed(0), callback=check
    )
    assert seen["max_violation"] > 0.1


def test_reuse_adds_previous_rollouts_and_same_seed_reproduces():
    demos, _, reward = toy_problem(T=12)
    sizes = []
    cfg = StompConfig(iterations=4, rollouts=6, reuse=2, tol=0.0)
    a = stomp(
        demos,
        reward,
        cfg,
        torch.Generator().manual_seed(5),
        callback=lambda it, s, x: sizes.append(x.shape[0]),
    )
    assert sizes == [6, 8, 8, 8]
    b = stomp(demos, reward, cfg, torch.Generator().manual_seed(5))
    torch.testing.assert_close(a.trajectory, b.trajectory, rtol=0, atol=0)


def test_float32_and_straight_line_init():
    demos, _, reward = toy_problem(T=15, dtype=torch.float32)
    half = TrajectoryGaussian(demos.mean.clone(), demos.covariance)
    half.mean[7, 1] = 4.0  # a bump the straight line does not have
    res = stomp(
        half,
        reward,
        StompConfig(iterations=3, init="straight_line"),
        torch.Generator().manual_seed(0),
    )
    assert res.trajectory.dtype == torch.float32
    torch.testing.assert_close(res.initial, demos.mean, rtol=0, atol=1e-5)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        (dict(rollouts=1), "rollouts"),
        (dict(iterations=0), "iterations"),
        (dict(noise="pink"), "noise"),
        (dict(noise_std=0.0), "noise_std"),
        (dict(noise_std=math.nan), "noise_std"),
        (dict(noise_decay=1.5), "noise_decay"),
        (dict(h=0.0), "h"),
        (dict(smoothness_weight=-1.0), "smoothness_weight"),
        (dict(step_size=0.0), "step_size"),
        (dict(reuse=30), "reuse"),
        (dict(init="spline"), "init"),
        (dict(patience=0), "patience"),
        (dict(lower=[0.0]), "lower"),
        (dict(lower=[0.0, 1.0], upper=[1.0, 1.0]), "DoF 1"),
        (dict(lower=[1.0, -1.0]), "start"),
    ],
)
def test_bad_parameters_raise(kwargs, key):
    demos, _, reward = toy_problem(T=10)
    with pytest.raises(UserInputError, match=key):
        stomp(demos, reward, StompConfig(**kwargs))


def test_bad_problem_raises():
    demos, _, reward = toy_problem(T=10)
    with pytest.raises(UserInputError, match="T >= 3"):
        stomp(demos.window(0, 2), reward)
    with pytest.raises(UserInputError, match="init"):
        stomp(demos, reward, init=torch.zeros(9, 2, **F64))
    with pytest.raises(ValueError, match="per-step rewards"):
        stomp(demos, lambda x: x.sum((-2, -1)), StompConfig(iterations=1))


# ------------------------------------------------------------------ metrics
def test_trajectory_metrics_against_independent_computations():
    demos, scene, _ = toy_problem(T=10)
    g = torch.Generator().manual_seed(0)
    cov = torch.randn(20, 20, generator=g, **F64)
    demos = TrajectoryGaussian(demos.mean, cov @ cov.T + torch.eye(20, **F64))
    x = demos.mean + torch.randn(10, 2, generator=g, **F64)
    x[4] = torch.tensor([5.0, 0.5], **F64)  # inside the circle
    m = trajectory_metrics(x, demos, scene.analytic_sdf)
    mvn = torch.distributions.MultivariateNormal(demos.flat_mean, demos.covariance)
    torch.testing.assert_close(
        m["demo_log_likelihood"], float(mvn.log_prob(x.reshape(-1))), rtol=1e-10, atol=1e-10
    )
    dev = max(math.dist(a.tolist(), b.tolist()) for a, b in zip(x, demos.mean, strict=True))
    torch.testing.assert_close(m["max_deviation"], dev, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(m["jerk"], float(mean_squared_jerk(x[None])), rtol=1e-12, atol=0)
    assert m["collision_free"] == 0.0
    far = demos.mean.clone()
    far[:, 1] = 5.0
    assert trajectory_metrics(far, demos, scene.analytic_sdf)["collision_free"] == 1.0
