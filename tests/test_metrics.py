"""Metric definitions of metrics.json against hand-made Gaussians and an analytic SDF."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch.distributions import MultivariateNormal, kl_divergence
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.metrics import (
    CONDITIONED_KEYS,
    METRIC_KEYS,
    compute_metrics,
    conditioned_metrics,
    demo_extent,
    far_steps,
    mean_squared_jerk,
    obstacle_cost,
)

T, D = 12, 2
WALL = -3.0  # obstacle: the half plane y < WALL


def wall_sdf(p):
    """Signed distance to the half plane y < WALL (exact)."""
    return p[..., 1] - WALL


def diag_gaussian(mean, var):
    return TrajectoryGaussian(mean, torch.diag(var.reshape(-1)))


def make_problem():
    t = torch.arange(T, dtype=torch.float64)
    demo_mean = torch.stack([t, torch.zeros(T, dtype=torch.float64)], -1)  # (T, 2)
    demo_mean[2, 1] = -2.5  # sdf 0.5 <= eps = 1: the only "near" step
    demo_var = torch.full((T, D), 1.0, dtype=torch.float64)
    demo_var[:, 1] = 0.5
    final_mean = demo_mean.clone()
    final_mean[2, 1] = 0.0  # moved 2.5 away from the wall at t = 2
    final_mean[5] += 2.0  # and (2, 2) at t = 5: the max deviation is |(2, 2)| = 2.83 > 2.5
    final_var = demo_var * 4.0  # near the obstacle: ratio 4
    final_var[7:, 0] = demo_var[7:, 0] * 0.25  # far steps (t >= 7 for S = 2): 0.25, 0.5
    final_var[7:, 1] = demo_var[7:, 1] * 0.5
    demos = diag_gaussian(demo_mean, demo_var)
    final = diag_gaussian(final_mean, final_var)
    initial = diag_gaussian(demo_mean, demo_var * 2.0)
    result = SimpleNamespace(
        initial=initial,
        seconds=1.25,
        iterations=7,
        status="converged",
        merge=SimpleNamespace(repaired=True),
    )
    return demos, final, initial, result


def test_far_steps_matches_a_loop():
    near = torch.zeros(20, dtype=torch.bool)
    near[[4, 5, 15]] = True
    got = far_steps(near, 2)
    want = [all(abs(t - s) > 4 for s in (4, 5, 15)) for t in range(20)]
    assert got.tolist() == want
    assert far_steps(torch.zeros(5, dtype=torch.bool), 3).all()  # nothing near: all far
    with pytest.raises(UserInputError, match="bool mask"):
        far_steps(near.long(), 2)  # an int mask would index steps 0 and 1


def test_mean_squared_jerk_matches_numpy():
    x = torch.randn(5, 9, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    want = np.mean(np.diff(x.numpy(), n=3, axis=1) ** 2)
    assert_close(float(mean_squared_jerk(x)), float(want), rtol=1e-12, atol=0)


def test_obstacle_cost_closed_form():
    x = torch.zeros(3, 4, 2, dtype=torch.float64)
    x[..., 1] = WALL + torch.tensor([0.5, 2.0, -1.0, 0.0], dtype=torch.float64)  # sdf per step
    x[1, :, 1] = 10.0  # far away: no cost
    eps = 1.0
    per_traj = [(eps - 0.5) + 0.0 + (eps + 1.0) + eps, 0.0, (eps - 0.5) + (eps + 1.0) + eps]
    assert_close(obstacle_cost(x, wall_sdf, eps), sum(per_traj) / 3, rtol=1e-12, atol=0)
    # window samples (W=2, N=3, S=4): sum of window means rescaled by T / (W S)
    xw = torch.stack([x, x])
    assert_close(
        obstacle_cost(xw, wall_sdf, eps, T=6), 2 * sum(per_traj) / 3 * 6 / 8, rtol=1e-12, atol=0
    )
    with pytest.raises(ValueError, match="needs T"):
        obstacle_cost(xw, wall_sdf, eps)


def test_compute_metrics_definitions():
    demos, final, initial, result = make_problem()
    m = compute_metrics(
        final, demos, wall_sdf, 1.0, 2, result, torch.Generator().manual_seed(3), n_samples=1000
    )
    assert tuple(m) == METRIC_KEYS

    # independent recomputation from the same random stream: q first, then d
    g = torch.Generator().manual_seed(3)
    x, y = final.sample(1000, g), demos.sample(1000, g)
    assert m["collision_free_rate"] == float((x[..., 1] > WALL).all(-1).double().mean())
    assert m["safety_free_rate"] == float((x[..., 1] > WALL + 1.0).all(-1).double().mean())
    jx = np.mean(np.diff(x.numpy(), n=3, axis=1) ** 2)
    jy = np.mean(np.diff(y.numpy(), n=3, axis=1) ** 2)
    assert_close(m["jerk_ratio"], float(jx / jy), rtol=1e-10, atol=0)

    # closed forms: independent steps, P(all y_t > WALL) = prod_t Phi((mu_t - WALL) / s_t)
    s = final.variance[:, 1].sqrt()
    phi = 0.5 * (1 + torch.erf((final.mean[:, 1] - WALL) / s / math.sqrt(2)))
    assert_close(m["collision_free_rate"], float(phi.prod()), rtol=0, atol=0.05)
    # E||d3 x||^2 for diagonal covariances: ||d3 mu||^2 + sum of squared filter taps x var
    taps = torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=torch.float64).square()

    def expected_jerk(g):
        dm = np.diff(g.mean.numpy(), n=3, axis=0)
        v = g.variance
        var = sum(taps[k] * v[k : T - 3 + k] for k in range(4))  # (T-3, D)
        return float(np.mean(dm**2) + var.mean())

    assert_close(m["jerk_ratio"], expected_jerk(final) / expected_jerk(demos), rtol=0.1, atol=0)

    kl = kl_divergence(
        MultivariateNormal(final.flat_mean, final.covariance),
        MultivariateNormal(demos.flat_mean, demos.covariance),
    )
    assert_close(m["kl_to_demos"], float(kl), rtol=1e-10, atol=0)
    kl0 = kl_divergence(
        MultivariateNormal(initial.flat_mean, initial.covariance),
        MultivariateNormal(demos.flat_mean, demos.covariance),
    )
    assert_close(m["kl_to_demos_initial"], float(kl0), rtol=1e-10, atol=0)
    assert_close(m["mean_max_deviation"], 8.0**0.5, rtol=1e-12, atol=0)  # Euclidean, per step
    # near = {2} (demo mean 0.5 from the wall), S = 2: far = t > 6; ratios 0.25 and 0.5
    assert_close(m["variance_ratio_far"], 0.375, rtol=1e-12, atol=0)
    assert m["optimize_seconds"] == 1.25 and m["iterations"] == 7
    assert m["converged"] is True and m["status"] == "converged"
    assert m["merge_repaired"] is True
    assert m["warnings"] == []
    json.dumps(m, allow_nan=False)  # JSON-ready


def test_variance_ratio_far_null_and_all_far():
    demos, final, _, result = make_problem()
    g = torch.Generator().manual_seed(0)
    m = compute_metrics(final, demos, wall_sdf, 1.0, 6, result, g, n_samples=50)
    assert m["variance_ratio_far"] is None  # |t - 2| > 12 never holds for T = 12
    assert any("variance_ratio_far" in n for n in m["notes"]) and m["warnings"] == []

    def far_away(p):
        return p[..., 1] + 100.0

    m = compute_metrics(final, demos, far_away, 1.0, 6, result, g, n_samples=50)
    want = (final.variance / demos.variance).mean()  # no near step: every step is far
    assert_close(m["variance_ratio_far"], float(want), rtol=1e-12, atol=0)
    assert m["collision_free_rate"] == 1.0


def test_non_finite_values_become_null_with_a_warning():
    demos, final, _, result = make_problem()
    result.seconds = float("nan")
    result.status = "max_iterations"
    m = compute_metrics(
        final, demos, wall_sdf, 1.0, 2, result, torch.Generator().manual_seed(0), n_samples=20
    )
    assert m["optimize_seconds"] is None
    assert any("optimize_seconds" in w for w in m["warnings"])
    assert m["converged"] is False
    json.dumps(m, allow_nan=False)


def test_short_trajectory_has_no_jerk():
    mean = torch.zeros(3, 2, dtype=torch.float64)
    g3 = diag_gaussian(mean, torch.ones(3, 2, dtype=torch.float64))
    result = SimpleNamespace(
        initial=g3,
        seconds=0.1,
        iterations=1,
        status="converged",
        merge=SimpleNamespace(repaired=False),
    )
    m = compute_metrics(
        g3, g3, wall_sdf, 1.0, 2, result, torch.Generator().manual_seed(0), n_samples=10
    )
    assert m["jerk_ratio"] is None
    assert_close(m["kl_to_demos"], 0.0, rtol=0, atol=1e-12)


def test_compute_metrics_takes_a_loaded_result_and_names_bad_arguments():
    demos, final, _, result = make_problem()
    g = torch.Generator().manual_seed(0)
    loaded = SimpleNamespace(**{**vars(result), "merge": {"kind": "average", "repaired": True}})
    m = compute_metrics(final, demos, wall_sdf, 1.0, 2, loaded, g, n_samples=20)
    assert m["merge_repaired"] is True  # load_result keeps the merge info as a dict
    short = diag_gaussian(demos.mean[:-1], torch.ones(T - 1, D, dtype=torch.float64))
    cases = [
        ((short, demos, wall_sdf, 1.0, 2), "final is"),
        ((final, demos, wall_sdf, 1.0, "3/15"), "window_size"),
        ((final, demos, wall_sdf, 0.0, 2), "safety_radius"),
    ]
    for args, match in cases:
        with pytest.raises(UserInputError, match=match):
            compute_metrics(*args, result, g, n_samples=20)
    with pytest.raises(UserInputError, match="n_samples"):
        compute_metrics(final, demos, wall_sdf, 1.0, 2, result, g, n_samples=0)


# ------------------------------------------------------------- variance_ratio_distant


def distant_problem():
    """Demo mean x_t = t, y_t rising in steps, so sdf = y + 3 to the wall is 1, 3, 4, 5 for
    t in [0, 3), [3, 6), [6, 9), [9, 12); variance ratio q/d = (t + 1) (dof + 1) / 10."""
    t = torch.arange(T, dtype=torch.float64)
    y = torch.tensor([-2.0] * 3 + [0.0] * 3 + [1.0] * 3 + [2.0] * 3, dtype=torch.float64)
    demo_mean = torch.stack([t, y], -1)  # (T, 2)
    demo_var = torch.full((T, D), 0.5, dtype=torch.float64)
    ratio = (t[:, None] + 1) * torch.tensor([1.0, 2.0], dtype=torch.float64) / 10  # (T, D)
    demos = diag_gaussian(demo_mean, demo_var)
    final = diag_gaussian(demo_mean, demo_var * ratio)
    result = SimpleNamespace(
        initial=demos,
        seconds=0.5,
        iterations=3,
        status="converged",
        merge=SimpleNamespace(repaired=False),
    )
    return demos, final, result


def spread(demo_mean, c):
    """(2, T, 2) demonstrations: the mean shifted by -c and +c in y (their mean is the mean)."""
    off = torch.tensor([0.0, c], dtype=torch.float64)
    return torch.stack([demo_mean - off, demo_mean + off])


def test_variance_ratio_distant_closed_form():
    demos, final, result = distant_problem()
    g = torch.Generator().manual_seed(0)
    # extent of the demo mean alone: x spans 11, y spans 4 -> sqrt(137) = 11.70, a quarter
    # is 2.93: distant = sdf in {3, 4, 5} = t >= 3; ratio = 0.15 (t + 1) averaged: 0.15 * 8
    assert_close(float(demo_extent(demos.mean)), math.sqrt(137.0), rtol=1e-12, atol=0)
    clearance = wall_sdf(demos.mean)
    assert (clearance > 0.25 * math.sqrt(137.0)).tolist() == [t >= 3 for t in range(T)]
    m = compute_metrics(final, demos, wall_sdf, 0.5, 1, result, g, n_samples=20)
    assert tuple(m) == METRIC_KEYS
    assert_close(m["variance_ratio_distant"], 0.15 * 8.0, rtol=1e-12, atol=0)
    # demos spread +-3 in y: y spans 10 -> extent sqrt(221) = 14.87, a quarter 3.72:
    # distant = sdf in {4, 5} = t >= 6; ratio 0.15 * mean(7..12) = 0.15 * 9.5
    wide = spread(demos.mean, 3.0)
    assert_close(float(demo_extent(wide)), math.sqrt(221.0), rtol=1e-12, atol=0)
    m = compute_metrics(
        final, demos, wall_sdf, 0.5, 1, result, g, n_samples=20, demo_positions=wide
    )
    assert_close(m["variance_ratio_distant"], 0.15 * 9.5, rtol=1e-12, atol=0)
    # the same by brute force over the steps, the ratio taken from the Gaussians
    r = (final.variance / demos.variance)[6:]
    assert_close(m["variance_ratio_distant"], float(r.mean()), rtol=1e-12, atol=0)
    assert m["warnings"] == []
    # variance_ratio_far is left as it was: near = sdf <= 0.5 never holds, all steps far
    assert_close(
        m["variance_ratio_far"], float((final.variance / demos.variance).mean()), rtol=1e-12, atol=0
    )
    # float32 demo positions are taken in the distribution's dtype
    m32 = compute_metrics(
        final, demos, wall_sdf, 0.5, 1, result, g, n_samples=20, demo_positions=wide.float()
    )
    assert_close(m32["variance_ratio_distant"], 0.15 * 9.5, rtol=1e-6, atol=0)


def test_variance_ratio_distant_null_with_a_warning_and_bad_positions():
    demos, final, result = distant_problem()
    g = torch.Generator().manual_seed(0)
    # spread +-8: y spans 20 -> extent sqrt(521) = 22.8, a quarter 5.7 > the largest sdf 5
    m = compute_metrics(
        final,
        demos,
        wall_sdf,
        0.5,
        1,
        result,
        g,
        n_samples=20,
        demo_positions=spread(demos.mean, 8.0),
    )
    assert m["variance_ratio_distant"] is None
    (w,) = [n for n in m["notes"] if "variance_ratio_distant" in n]
    assert "5.706" in w and "largest clearance is 5" in w
    assert m["variance_ratio_far"] is not None  # the other rule still has steps
    json.dumps(m, allow_nan=False)
    bad = [demos.mean, torch.zeros(2, T, 3, dtype=torch.float64), demos.mean.tolist()]
    for positions in bad:
        with pytest.raises(UserInputError, match="demo_positions"):
            compute_metrics(
                final, demos, wall_sdf, 0.5, 1, result, g, n_samples=20, demo_positions=positions
            )


# ------------------------------------------------------------ conditioned jerk_ratio


def smooth_gaussian(T, D, seed=0, scale=0.05):  # noqa: N803
    """Smooth-in-time trajectory Gaussian (T, D), DoFs correlated."""
    g = torch.Generator().manual_seed(seed)
    z = torch.linspace(0, 1, T, dtype=torch.float64)
    k = torch.exp(-0.5 * (z[:, None] - z[None]) ** 2 / 0.3**2) + 1e-3 * torch.eye(
        T, dtype=torch.float64
    )
    a = torch.randn(D, D, generator=g, dtype=torch.float64)
    cov = torch.kron(k, a @ a.T / D + 0.2 * torch.eye(D, dtype=torch.float64)) * scale**2
    mean = torch.stack([z, z**2, torch.sin(3 * z)][:D], dim=1)
    return TrajectoryGaussian(mean, 0.5 * (cov + cov.T))


def third_difference_matrix(T, D):  # noqa: N803
    """A with (A x)[t, d] = x[t+3, d] - 3 x[t+2, d] + 3 x[t+1, d] - x[t, d], time-major."""
    a = torch.zeros(T - 3, T, dtype=torch.float64)
    for t in range(T - 3):
        a[t, t : t + 4] = torch.tensor([-1.0, 3.0, -3.0, 1.0], dtype=torch.float64)
    return torch.kron(a, torch.eye(D, dtype=torch.float64))


def test_conditioned_jerk_ratio_against_the_same_samples_and_the_closed_form():
    from torch_demoopt.promp.pipeline import (
        ProMPConfig,
        condition_on_goal,
        promp_from_distribution,
        trajectory_gaussian,
    )

    Tc, Dc = 16, 3  # noqa: N806
    p = promp_from_distribution(smooth_gaussian(Tc, Dc, 1), ProMPConfig(n_basis=8))
    d = promp_from_distribution(smooth_gaussian(Tc, Dc, 2, scale=0.02), ProMPConfig(n_basis=8))
    goal = torch.tensor([1.0, 1.0, 0.1], dtype=torch.float64)
    cond, ref = condition_on_goal(p, goal, 0.01), condition_on_goal(d, goal, 0.01)

    def free(x):
        return torch.ones(x.shape[:-1], dtype=torch.float64)

    n = 4000
    m = conditioned_metrics(cond, ref, goal, free, 0.1, Tc, torch.Generator().manual_seed(7), n)
    assert tuple(m) == CONDITIONED_KEYS
    # the same generator, p_g first and then d_g, numpy third differences
    gen = torch.Generator().manual_seed(7)
    pg, dg = trajectory_gaussian(cond, Tc), trajectory_gaussian(ref, Tc)
    x, y = pg.sample(n, gen), dg.sample(n, gen)
    want = np.mean(np.diff(x.numpy(), n=3, axis=1) ** 2) / np.mean(
        np.diff(y.numpy(), n=3, axis=1) ** 2
    )
    assert_close(m["jerk_ratio"], float(want), rtol=1e-10, atol=0)
    # and its expectation: E||A x||^2 = ||A mu||^2 + tr(A Sigma A^T), per Gaussian
    a = third_difference_matrix(Tc, Dc)

    def expected(g):
        return float((a @ g.flat_mean).square().sum() + torch.trace(a @ g.covariance @ a.T))

    assert_close(m["jerk_ratio"], expected(pg) / expected(dg), rtol=0.1, atol=0)
    assert m["jerk_ratio"] > 1.2  # not trivially 1: d_g is the tighter of the two
    # without a reference: null, like kl_to_demos, and nothing else changes
    none = conditioned_metrics(cond, None, goal, free, 0.1, Tc, torch.Generator().manual_seed(7), n)
    assert none["jerk_ratio"] is None and none["kl_to_demos"] is None
    assert none["collision_free_rate"] == m["collision_free_rate"]
    assert_close(none["goal_error"], m["goal_error"], rtol=0, atol=0)


def test_conditioned_jerk_ratio_is_null_for_short_trajectories():
    from torch_demoopt.promp.pipeline import ProMPConfig, promp_from_distribution

    p = promp_from_distribution(smooth_gaussian(8, 3, 3), ProMPConfig(n_basis=4))
    goal = torch.tensor([1.0, 1.0, 0.1], dtype=torch.float64)

    def free(x):
        return torch.ones(x.shape[:-1], dtype=torch.float64)

    m = conditioned_metrics(p, p, goal, free, 0.1, 3, torch.Generator().manual_seed(0), 50)
    assert m["jerk_ratio"] is None
    assert any("jerk_ratio" in n and "T=3" in n for n in m["notes"]) and "warnings" not in m
    json.dumps(m, allow_nan=False)
