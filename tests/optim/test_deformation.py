"""optimizer.policy=deformation: the family, its closed forms, and the optimiser on toys."""

import math

import pytest
import torch
from torch.testing import assert_close
from toys import circle_reward, toy_demos

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.deformation import SmoothDeformation
from torch_demoopt.optim.optimize import OptimizerConfig, WindowConfig, optimize

DT = torch.float64


def random_theta(family: SmoothDeformation, seed: int, scale: float = 0.3) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return scale * torch.randn(2, family.J, family.D, generator=g, dtype=DT)


def deformation_config(**kw) -> OptimizerConfig:
    return OptimizerConfig(**{"policy": "deformation", "samples": 100, **kw})


@pytest.fixture(scope="module")
def d():
    return toy_demos(21)


# ------------------------------------------------------------------------ the family
def test_theta_zero_is_d(d):
    family = SmoothDeformation(d, 11)
    q = family.gaussian(family.zeros())
    assert_close(q.mean, d.mean, rtol=0, atol=0)
    assert_close(q.covariance, d.covariance, rtol=0, atol=0)
    assert float(family.kl(family.zeros())) == pytest.approx(0.0, abs=1e-10)


def test_gaussian_is_the_affine_map_of_d(d):
    """x = mu + delta + a * (x_d - mu): mean mu + delta, covariance diag(a) Sigma diag(a)."""
    family = SmoothDeformation(d, 7)
    theta = random_theta(family, 0)
    delta = (family.phi @ theta[0] * family.unit).reshape(-1)
    a = torch.exp(family.phi @ theta[1].clamp(max=0.0)).reshape(-1)  # never wider than d
    assert float(a.max()) <= 1.0 and float(a.min()) < 1.0
    q = family.gaussian(theta)
    assert_close(q.flat_mean, d.flat_mean + delta, rtol=0, atol=1e-12)
    assert_close(q.covariance, torch.diag(a) @ d.covariance @ torch.diag(a), rtol=1e-12, atol=1e-12)
    u = torch.randn(5, d.T * d.D, generator=torch.Generator().manual_seed(1), dtype=DT)
    x = family.apply(theta, u)  # (5, T, D)
    assert_close(x.reshape(5, -1), d.flat_mean + delta + a * u, rtol=0, atol=1e-12)


@pytest.mark.parametrize("window", [3, 7, 21])
def test_closed_form_kl_against_the_gaussians(d, window):
    family = SmoothDeformation(d, window)
    t1, t2 = random_theta(family, 2), random_theta(family, 3)
    q1, q2 = family.gaussian(t1), family.gaussian(t2)
    assert_close(family.kl(t1, t2), q1.kl(q2), rtol=1e-8, atol=1e-8)
    assert_close(family.kl(t1), q1.kl(d), rtol=1e-8, atol=1e-8)


def test_kl_of_a_pure_mean_shift_is_the_mahalanobis_norm(d):
    """A known deformation: shift only, KL(q || d) = delta^T Sigma^-1 delta / 2."""
    family = SmoothDeformation(d, 11)
    theta = family.zeros()
    theta[0, 2] = torch.tensor([0.5, -0.2], dtype=DT)
    delta = (family.phi @ theta[0] * family.unit).reshape(-1)
    want = 0.5 * delta @ torch.linalg.solve(d.covariance, delta)
    assert_close(family.kl(theta), want, rtol=1e-9, atol=1e-12)


def test_squared_jerk_of_a_known_deformation_matches_its_closed_form(d):
    """E ||third difference||^2 of q_theta's samples = ||D3 mu||^2 + tr(D3 Sigma D3^T)."""
    family = SmoothDeformation(d, 7)
    theta = random_theta(family, 4)
    q = family.gaussian(theta)
    T, D = d.T, d.D  # noqa: N806
    d3 = torch.zeros(T - 3, T, dtype=DT)
    for i in range(T - 3):
        d3[i, i : i + 4] = torch.tensor([-1.0, 3.0, -3.0, 1.0], dtype=DT)
    op = torch.kron(d3, torch.eye(D, dtype=DT))  # time-major
    want = (op @ q.flat_mean).square().sum() + torch.trace(op @ q.covariance @ op.T)
    u = family.sample_deviations(40000, torch.Generator().manual_seed(5))
    x = family.apply(theta, u).reshape(40000, -1)
    got = (x @ op.T).square().sum(-1).mean()
    assert_close(got, want, rtol=0.03, atol=0)


def test_local_bumps_follow_the_window_size(d):
    active = torch.zeros(d.T, dtype=torch.bool)
    active[10] = True
    small, large = SmoothDeformation(d, 3), SmoothDeformation(d, 21)
    reach_small = small.centres[small.local(active)]
    reach_large = large.centres[large.local(active)]
    assert float((reach_small - 10).abs().max()) <= 1.0
    assert float((reach_large - 10).abs().max()) <= 10.0
    assert int(large.local(active).sum()) >= 2
    assert not bool(small.local(torch.zeros(d.T, dtype=torch.bool)).any())


# ------------------------------------------------------------------------ the optimiser
def test_no_obstacle_returns_d_exactly(d):
    res = optimize(
        d,
        lambda x: x.new_zeros(x.shape[:-1]),
        deformation_config(iterations=30),
        WindowConfig(size="7"),
        generator=torch.Generator().manual_seed(0),
    )
    assert_close(res.final.mean, d.mean, rtol=0, atol=0)
    assert_close(res.final.covariance, d.covariance, rtol=0, atol=0)
    assert res.status == "converged"
    assert res.merge.kind == "deformation"


@pytest.fixture(scope="module")
def d41():
    """Demos whose spread is small against the obstacle: a local encounter."""
    return toy_demos(41, spread=0.3)


@pytest.fixture(scope="module")
def avoided(d41):
    d = d41
    center = d.mean[20].tolist()
    reward = circle_reward(center, radius=0.4, eps=0.3)
    res = optimize(
        d,
        reward,
        deformation_config(iterations=60),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
    )
    return res, center


def test_an_obstacle_on_the_mean_is_avoided_locally(d41, avoided):
    d = d41
    res, center = avoided
    x = res.final.sample(2000, torch.Generator().manual_seed(1))  # fresh samples
    dist = (x - torch.tensor(center, dtype=DT)).norm(dim=-1) - 0.4
    assert float((dist > 0).all(-1).double().mean()) >= 0.97
    # away from the encounter the demos' distribution is untouched (up to the bumps' tails)
    far = torch.cat([torch.arange(0, 6), torch.arange(35, 41)])
    ratio = (res.final.variance / d.variance).mean(-1)  # (T,)
    assert_close(ratio[far], torch.ones(12, dtype=DT), rtol=0, atol=1e-3)
    shift = (res.final.mean - d.mean).norm(dim=-1)
    assert float(shift[far].max()) < 1e-3 * float(shift.max())
    assert float(shift.max()) > 0.1  # ... and near the obstacle the motion did change
    assert 0.0 < float(res.final.kl(d)) < 1000.0  # a bend of a few demo std, not a blow-up


def test_the_step_bound_holds_every_iteration(avoided):
    res, _ = avoided
    h = res.history
    # epsilon = 2 per window: a step moving n steps of a size-5 window may use 2 max(1, n / 5)
    assert bool((h["reps/kl_bound"] >= 2.0).all())
    assert bool((h["reps/kl_step"] <= h["reps/kl_bound"] + 1e-9).all())
    assert float(h["reps/kl_bound"].max()) > 2.0  # the encounter spans more than one window


def test_result_is_deterministic_given_the_generator(d):
    reward = circle_reward(d.mean[10].tolist())
    runs = [
        optimize(
            d,
            reward,
            deformation_config(iterations=5),
            WindowConfig(size="7"),
            generator=torch.Generator().manual_seed(3),
        ).final
        for _ in range(2)
    ]
    assert_close(runs[0].mean, runs[1].mean, rtol=0, atol=0)


def test_float32_runs(d):
    d32 = TrajectoryGaussian(d.mean.float(), d.covariance.float())
    c = d.mean[10].float()

    def reward(x):
        return -100.0 * torch.clamp(0.3 - ((x - c).norm(dim=-1) - 0.4), min=0) / 0.3

    res = optimize(
        d32,
        reward,
        deformation_config(iterations=5),
        WindowConfig(size="7"),
        generator=torch.Generator().manual_seed(0),
    )
    assert res.final.mean.dtype == torch.float32
    assert bool(torch.isfinite(res.final.covariance).all())


def test_a_reward_without_gradient_is_refused(d):
    reward = circle_reward(d.mean[10].tolist())

    def detached(x):
        return reward(x).detach()

    with pytest.raises(UserInputError, match="differentiate"):
        optimize(d, detached, deformation_config(iterations=3), WindowConfig(size="7"))


def test_a_start_at_d_itself_is_accepted(d):
    """(the joint-space refinement passes init = d)"""
    res = optimize(
        d,
        lambda x: x.new_zeros(x.shape[:-1]),
        deformation_config(iterations=2),
        WindowConfig(size="7"),
        init=d,
    )
    assert_close(res.final.mean, d.mean, rtol=0, atol=0)


@pytest.mark.parametrize("arg", ["init", "eta_init", "reoptimize"])
def test_warm_start_arguments_are_refused(d, arg):
    value = {
        "init": toy_demos(21, seed=1),
        "eta_init": torch.zeros(15, dtype=DT),
        "reoptimize": torch.ones(15, dtype=torch.bool),
    }[arg]
    with pytest.raises(UserInputError, match="policy=gaussian"):
        optimize(
            d,
            lambda x: x.new_zeros(x.shape[:-1]),
            deformation_config(iterations=2),
            WindowConfig(size="7"),
            **{arg: value},
        )


def test_an_unknown_policy_is_refused(d):
    with pytest.raises(UserInputError, match="optimizer.policy"):
        optimize(d, lambda x: x.new_zeros(x.shape[:-1]), OptimizerConfig(policy="bogus"))


def test_window_size_sets_locality(d41):
    """Smaller windows change less of the movement (the seed's Figs. 3.11, 3.16)."""
    d = d41
    reward = circle_reward(d.mean[20].tolist(), radius=0.4, eps=0.3)
    far = []
    for size in ("3", "21"):
        res = optimize(
            d,
            reward,
            deformation_config(iterations=40),
            WindowConfig(size=size),
            generator=torch.Generator().manual_seed(0),
        )
        change = (res.final.mean - d.mean).norm(dim=-1)  # (T,)
        far.append(float(change[[0, 5, 10, 30, 35, 40]].max()))
    assert far[0] < far[1]
    assert math.isfinite(far[1])


def test_updates_evaluate_a_pointwise_reward_where_they_move_only(d41):
    """Inside an update the reward sees the moved steps; `pointwise = False` gets all."""
    base = circle_reward(d41.mean[20].tolist(), radius=0.4, eps=0.3)
    seen = {"pointwise": set(), "whole": set()}

    def pointwise(x):
        seen["pointwise"].add(x.shape[-2])
        return base(x)

    def whole(x):
        seen["whole"].add(x.shape[-2])
        assert x.shape[-2] == d41.T  # knows absolute time
        return base(x)

    whole.pointwise = False
    results = []
    for reward in (pointwise, whole):
        results.append(
            optimize(
                d41,
                reward,
                deformation_config(iterations=4),
                WindowConfig(size="5"),
                generator=torch.Generator().manual_seed(0),
            ).final
        )
    assert min(seen["pointwise"]) < d41.T and seen["whole"] == {d41.T}
    # the same optimisation either way: the steps left out do not move
    assert_close(results[0].mean, results[1].mean, rtol=1e-9, atol=1e-9)


def test_units_do_not_change_the_run():
    """The same demos in two units give the same deformation (theta is unit-free); a power
    of two keeps the scaled inputs exact, so what is compared is the algorithm alone."""
    runs = []
    for unit in (1.0, 1024.0):
        d = toy_demos(21)
        d = TrajectoryGaussian(d.mean * unit, d.covariance * unit**2)
        c = (d.mean[10] / unit).tolist()
        base = circle_reward(c, radius=0.4, eps=0.3)

        def reward(x, unit=unit, base=base):
            return base(x / unit)

        res = optimize(
            d,
            reward,
            deformation_config(iterations=6),
            WindowConfig(size="7"),
            generator=torch.Generator().manual_seed(0),
        )
        runs.append((res.final.mean / unit, res.final.covariance / unit**2))
    assert_close(runs[0][0], runs[1][0], rtol=1e-10, atol=1e-12)
    assert_close(runs[0][1], runs[1][1], rtol=1e-10, atol=1e-14)


def test_independent_windows_are_refused_with_the_policy_that_has_them(d):
    """window.coupled=false would be silently ignored by the deformation: it is an error."""
    with pytest.raises(UserInputError, match="optimizer.policy=gaussian"):
        optimize(
            d,
            lambda x: x.new_zeros(x.shape[:-1]),
            deformation_config(iterations=2),
            WindowConfig(size="7", coupled=False),
        )


# ------------------------------------------------------------- stratified rollouts
def test_strata_keep_every_rollout_when_each_stratum_fits():
    from torch_demoopt.optim.deformation import _strata

    r = torch.zeros(10, 4, dtype=DT)
    r[[1, 4, 7], 2] = -3.0  # three penalised rollouts
    index, weight = _strata(r, 7, torch.Generator().manual_seed(0))  # 3 and 7 rollouts
    assert sorted(index.tolist()) == list(range(10))
    assert_close(weight, torch.full((10,), 0.1, dtype=DT), rtol=0, atol=1e-15)


def test_strata_weights_make_an_unbiased_estimate_of_the_mean_reward():
    """Each stratum's weights add up to its share of the rollouts, and the weighted sum of
    any per-rollout value is, over the random draws, its mean over all rollouts."""
    from torch_demoopt.optim.deformation import _strata

    R, n = 300, 20  # noqa: N806
    g = torch.Generator().manual_seed(1)
    r = torch.zeros(R, 6, dtype=DT)
    hit = torch.rand(R, generator=g) < 0.3
    r[hit, 3] = -torch.rand(int(hit.sum()), generator=g, dtype=DT)
    value = torch.randn(R, generator=g, dtype=DT) + hit.to(DT)  # differs by stratum
    estimates = []
    for seed in range(400):
        index, weight = _strata(r, n, torch.Generator().manual_seed(seed))
        assert index.numel() == 2 * n and index.unique().numel() == 2 * n
        assert float(weight[hit[index]].sum()) == pytest.approx(float(hit.double().mean()))
        assert float(weight.sum()) == pytest.approx(1.0)
        estimates.append(float((weight * value[index]).sum()))
    est = torch.tensor(estimates, dtype=DT)
    se = float(est.std()) / math.sqrt(est.numel())
    assert abs(float(est.mean()) - float(value.mean())) < 4 * se
    assert float(est.std()) > 0  # the draws did vary: the test can fail


def test_rollouts_below_samples_is_refused(d):
    with pytest.raises(UserInputError, match="optimizer.rollouts=50"):
        optimize(d, circle_reward(d.mean[10].tolist()), deformation_config(rollouts=50))


def test_settled_is_a_paired_comparison_of_the_block_averages(d):
    from torch_demoopt.optim.deformation import _settled

    family = SmoothDeformation(d, 7)
    reward = circle_reward(d.mean[10].tolist())
    u = family.sample_deviations(500, torch.Generator().manual_seed(0))
    start = float(reward(family.apply(family.zeros(), u)).sum(-1).mean())
    still = [family.zeros()] * 6
    assert _settled(family, still, 3, u, reward, None, 0.05, start)  # no change: settled
    # a run that moves the mean off the obstacle block by block is not settled (B small,
    # so that the objective is the reward's gain: its KL grows quadratically with the shift)
    shift = family.zeros()
    shift[0] = 1.0
    moving = [k * 0.3 * shift for k in range(6)]
    assert not _settled(family, moving, 3, u, reward, None, 0.005, start)
    assert not _settled(family, moving[:5], 3, u, reward, None, 0.005, start)  # < 2 blocks


def test_inner_steps_grow_with_the_free_parameters():
    """5 L-BFGS steps up to 100 free parameters (letters, pick-and-place: 30-70), one more
    per 20 beyond, at most 10 (the KUKA's 210)."""
    from torch_demoopt.optim.deformation import _inner_steps

    assert [_inner_steps(n) for n in (1, 54, 100, 101, 120, 199, 210, 10_000)] == [
        5,
        5,
        5,
        6,
        6,
        10,
        10,
        10,
    ]


def test_stop_ends_the_run_with_that_iterate(d41):
    """`optimize(stop=...)`: the first iterate for which stop() is true is returned as it
    is (status "stopped"), not the average of the last block; the gaussian policy refuses
    it."""
    seen = []

    def stop(q):
        seen.append(q)
        return len(seen) == 3

    reward = circle_reward(d41.mean[20].tolist(), radius=0.4, eps=0.3)
    res = optimize(
        d41,
        reward,
        deformation_config(iterations=20),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
        stop=stop,
    )
    assert res.status == "stopped" and res.iterations == 3 and len(seen) == 3
    assert_close(res.final.mean, seen[-1].mean, rtol=0, atol=1e-12)
    assert_close(res.final.covariance, seen[-1].covariance, rtol=0, atol=1e-12)
    assert float(res.final.kl(d41)) > 0  # it moved: the stop came mid-run
    with pytest.raises(UserInputError, match="stop="):
        optimize(d41, reward, OptimizerConfig(policy="gaussian"), stop=stop)
