"""The global consensus step of the coupled loop (optim/consensus.py)."""

import dataclasses

import pytest
import torch
from cli_helpers import TINY_PICK, run_job
from torch.testing import assert_close
from toys import circle_reward, toy_demos

from torch_demoopt.distributions.fit import uncorrelated_start
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.consensus import (
    GlobalConsensus,
    capped_steps,
    chain_terms,
    fit_encounter,
    from_information,
    interpolate_chain,
)
from torch_demoopt.optim.coupling import shared_weights
from torch_demoopt.optim.merge import chain_merge
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizerConfig,
    WindowConfig,
    optimize,
    validate,
)
from torch_demoopt.optim.reps import DemoTarget, interpolate, rb_update
from torch_demoopt.optim.warm_start import warm_start
from torch_demoopt.optim.windows import Windows

DT = torch.float64


def markov_gaussian(T=9, D=2, order=2, seed=0):
    """A Gaussian with a precision banded to `order` steps (Markov of that order in time)."""
    g = torch.Generator().manual_seed(seed)
    m = T * D
    step = torch.arange(m) // D
    band = ((step[:, None] - step[None, :]).abs() <= order).to(DT)
    a = torch.randn(m, m, generator=g, dtype=DT) * band
    prec = a @ a.T * band + m * torch.eye(m, dtype=DT)
    return TrajectoryGaussian(torch.randn(T, D, generator=g, dtype=DT), torch.linalg.inv(prec))


def window_marginals(p, windows):
    return p.windows(windows.starts, windows.size)


def test_equal_exponents_give_the_geometric_interpolation_of_markov_gaussians():
    """All a_w = a and consistent windows: g = d^a q^(1-a) (reps.interpolate, full M)."""
    d, q = markov_gaussian(seed=0), markov_gaussian(seed=1)
    windows = Windows.build(d.T, 3)  # order + 1 steps: the chain of the windows is exact
    dw, qw = window_marginals(d, windows), window_marginals(q, windows)
    demo = chain_terms(dw.flat_mean, dw.covariance, windows)
    policy = chain_terms(qw.flat_mean, qw.covariance, windows)
    for a in (0.0, 0.3, 1.0):
        g = interpolate_chain(demo, policy, torch.full((windows.W,), a, dtype=DT), windows)
        prec_q = torch.linalg.inv(q.covariance)[None]
        target = DemoTarget.from_moments(d.flat_mean[None], d.covariance[None])
        mean, cov = interpolate(q.flat_mean[None], prec_q, target, torch.tensor([a], dtype=DT))
        assert_close(g.flat_mean, mean[0], rtol=1e-9, atol=1e-9)
        assert_close(g.covariance, cov[0], rtol=1e-8, atol=1e-10)


def test_chain_terms_of_any_windows_sum_to_the_chain_merge():
    g = torch.Generator().manual_seed(3)
    windows = Windows.build(8, 3, stride=2)
    m = 3 * 2
    a = torch.randn(windows.W, m, m, generator=g, dtype=DT)
    cov = a @ a.mT + 0.1 * torch.eye(m, dtype=DT)  # inconsistent windows
    mean = torch.randn(windows.W, m, generator=g, dtype=DT)
    merged = from_information(chain_terms(mean, cov, windows), windows)
    expected, _ = chain_merge(mean, cov, windows, 2)
    assert_close(merged.flat_mean, expected.flat_mean, rtol=1e-8, atol=1e-9)
    assert_close(merged.covariance, expected.covariance, rtol=1e-8, atol=1e-10)


def test_capped_steps_are_the_penalised_steps_and_their_neighbours():
    active = torch.zeros(12, dtype=torch.bool)
    active[[0, 5, 6, 11]] = True
    expected = torch.zeros(12, dtype=torch.bool)
    expected[[0, 1, 4, 5, 6, 7, 10, 11]] = True
    before = active.clone()
    assert torch.equal(capped_steps(active), expected)
    assert torch.equal(active, before)  # the input is not modified
    assert not capped_steps(torch.zeros(5, dtype=torch.bool)).any()


def test_encounter_fit_equals_the_masked_rao_blackwellised_update():
    g = torch.Generator().manual_seed(3)
    M, N = 12, 300  # noqa: N806
    a = torch.randn(M, M, generator=g, dtype=DT)
    q_cov = a @ a.T / M + 0.5 * torch.eye(M, dtype=DT)
    b = torch.randn(M, M, generator=g, dtype=DT)
    g_cov = b @ b.T / M + 0.3 * torch.eye(M, dtype=DT)
    q_mean, g_mean = torch.randn(M, generator=g, dtype=DT), torch.randn(M, generator=g, dtype=DT)
    x = q_mean + torch.randn(N, M, generator=g, dtype=DT) @ torch.linalg.cholesky(q_cov).T
    w = torch.rand(N, generator=g, dtype=DT)
    active = torch.zeros(M, dtype=torch.bool)
    active[[3, 4, 5, 9]] = True
    ref_mean, ref_cov, _ = rb_update(  # the coupling hook hands the fit these weights
        x[None],
        x.new_zeros(1, N),
        active[None],
        q_mean[None],
        q_cov[None],
        g_mean[None],
        g_cov[None],
        x.new_ones(1),
        lambda _w: w[None],
    )
    mean, cov = fit_encounter(x - q_mean, torch.nonzero(active)[:, 0], q_mean, g_mean, g_cov, w)
    assert_close(mean, ref_mean[0], rtol=1e-10, atol=1e-10)
    assert_close(cov, ref_cov[0], rtol=1e-10, atol=1e-10)
    # off the active block it is g's conditional: the mean moves only through the gain
    assert not torch.allclose(mean, g_mean)


def test_mixed_exponents_of_inconsistent_windows_stay_positive_definite():
    g = torch.Generator().manual_seed(4)
    windows = Windows.build(10, 4)
    m = 4 * 2
    terms = []
    for _ in range(2):
        a = torch.randn(windows.W, m, m, generator=g, dtype=DT)
        cov = a @ a.mT + 0.05 * torch.eye(m, dtype=DT)
        terms.append(
            chain_terms(10 * torch.randn(windows.W, m, generator=g, dtype=DT), cov, windows)
        )
    exponents = torch.rand(windows.W, generator=g, dtype=DT)
    exponents[::3] = 0.0
    exponents[1::3] = 1.0
    merged = interpolate_chain(terms[0], terms[1], exponents, windows)
    assert float(torch.linalg.eigvalsh(merged.covariance).min()) > 0


# ---------------------------------------------------------------- toy problem
T = 31
SIZE = 5


@pytest.fixture(scope="module")
def demos():
    return toy_demos(T)


def zero_reward(x):
    return x.new_zeros(x.shape[:-1])


def test_without_obstacles_the_step_converges_to_the_demo_chain(demos):
    """Reward-free samples: a_w from the duals, g is the chain of the interpolations."""
    windows = Windows.build(T, SIZE)
    dw = window_marginals(demos, windows)
    target = DemoTarget.from_moments(dw.flat_mean, dw.covariance)
    consensus = GlobalConsensus.build(dw, target, windows, amax=0.01)
    chain, _ = chain_merge(dw.flat_mean, dw.covariance, windows, demos.D)
    q = uncorrelated_start(demos, 0.1)
    kl_start = float(q.kl(chain))
    gen, eta = torch.Generator().manual_seed(0), None
    for _ in range(25):
        x = q.sample(100, gen)
        r = zero_reward(x)
        couple = shared_weights(x, (r != 0).any(0), windows, q.mean, zero_reward)
        q, info = consensus.step(x, r, q, 1.0, 2.0, eta, couple)
        eta = info.eta
        assert float(info.kl_step.max()) <= 2.0 * (1 + 1e-6)  # the guard's bound per window
    assert float(q.kl(chain)) < 1e-3 * kl_start
    assert_close(q.variance, chain.variance, rtol=1e-3, atol=0)


def test_reward_free_runs_take_the_shared_exact_step(demos):
    """No penalised rollout ever: both consensus kinds run the same global exact step."""
    kw = dict(config=OptimizerConfig(policy="gaussian", B=1.0, iterations=8, samples=60))
    runs = [
        optimize(
            demos,
            zero_reward,
            window=WindowConfig(size=str(SIZE), consensus=kind),
            generator=torch.Generator().manual_seed(0),
            **kw,
        )
        for kind in ("average", "global")
    ]
    assert torch.equal(runs[0].final.mean, runs[1].final.mean)
    assert torch.equal(runs[0].final.covariance, runs[1].final.covariance)


def far_windows(demos, reward, windows):
    """Windows with no step within S steps of a step that > 1% of d's samples hit."""
    y = demos.sample(1000, torch.Generator().manual_seed(1000))
    hit = (reward(y) != 0).double().mean(0) > 0.01  # (T,)
    t = torch.arange(T)
    dist = (t[:, None] - t[hit][None, :]).abs().amin(-1)  # (T,)
    return (dist[windows.steps()] > windows.size).all(-1)


@pytest.fixture(scope="module")
def circle_runs(demos):
    """Both consensus kinds around a circle on the demo mean at t = 6."""
    center = demos.mean[6].clone()
    reward = circle_reward(center)
    runs = {
        kind: optimize(
            demos,
            reward,
            OptimizerConfig(policy="gaussian", B=1.0, iterations=60, samples=100),
            WindowConfig(size=str(SIZE), consensus=kind),
            generator=torch.Generator().manual_seed(0),
        )
        for kind in ("average", "global")
    }
    return runs, reward, center


def test_circle_is_avoided_and_far_windows_keep_the_demos(demos, circle_runs):
    runs, reward, center = circle_runs
    windows = Windows.build(T, SIZE)
    far = far_windows(demos, reward, windows)
    assert int(far.sum()) >= 5  # the comparison below has windows to compare

    def free_rate(dist):
        x = dist.sample(1000, torch.Generator().manual_seed(1))
        return float(((x - center).norm(dim=-1) > 0.4).all(-1).double().mean())

    def far_kl(dist):
        return window_marginals(dist, windows).kl(window_marginals(demos, windows))[far].max()

    assert free_rate(demos) < 0.9  # the circle really is in the demonstrations' way
    assert free_rate(runs["global"].final) >= 0.99
    kl_global, kl_average = (
        float(far_kl(runs["global"].final)),
        float(far_kl(runs["average"].final)),
    )
    assert kl_global < 0.05 * kl_average, (kl_global, kl_average)
    assert float(runs["global"].final.kl(demos)) < 0.2 * float(runs["average"].final.kl(demos))
    for v in runs["global"].history.values():
        assert torch.isfinite(v).all()


def test_warm_start_with_global_consensus(demos, circle_runs):
    """Kept windows keep their eta; windows the move cannot reach come back bit-exactly."""
    runs, reward, center = circle_runs
    res = runs["global"]
    window = WindowConfig(size=str(SIZE), consensus="global")
    out = warm_start(
        res.final,
        demos,
        circle_reward(center + torch.tensor([0.3, 0.0], dtype=DT)),
        before=reward,
        eta=res.eta,
        config=OptimizerConfig(policy="gaussian", B=1.0, samples=100, iterations=10),
        window=window,
        generator=torch.Generator().manual_seed(3),
    )
    windows = Windows.build(T, SIZE)
    reopt = out.reoptimized
    assert bool(reopt.any()) and not bool(reopt.all())
    assert torch.equal(out.eta[~reopt], res.eta[~reopt])
    touched = torch.zeros(T, dtype=torch.bool)
    touched[windows.steps()[reopt].reshape(-1)] = True
    exact = ~touched[windows.steps()].any(-1)
    assert bool(exact.any())
    prev = window_marginals(res.final, windows)
    assert torch.equal(out.windows.mean[exact], prev.mean[exact])
    assert torch.equal(out.windows.covariance[exact], prev.covariance[exact])
    assert not torch.equal(out.windows.mean[reopt], prev.mean[reopt])
    # a time budget stops after the first iteration, as for the averaging consensus
    budget = optimize(
        demos,
        reward,
        OptimizerConfig(policy="gaussian", B=1.0, samples=100, iterations=10),
        window,
        init=res.final,
        eta_init=res.eta,
        time_budget=1e-9,
        generator=torch.Generator().manual_seed(3),
    )
    assert budget.status == "time_budget" and budget.iterations == 1


def test_float32_global_step_is_finite(demos):
    d32 = demos.to(dtype=torch.float32)
    reward = circle_reward(demos.mean[6])

    def reward32(x):
        return reward(x.double()).float()

    res = optimize(
        d32,
        reward32,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=4, samples=60),
        WindowConfig(size=str(SIZE), consensus="global"),
        generator=torch.Generator().manual_seed(0),
    )
    assert res.final.mean.dtype == torch.float32
    assert int((res.history["reward/free_fraction"] < 1).sum()) >= 1  # the step really ran
    for v in res.history.values():
        assert torch.isfinite(v).all()


@pytest.mark.parametrize(
    "change,word",
    [
        (dict(consensus="bogus"), "window.consensus='bogus' is unknown"),
        (dict(consensus="global", coupled=False), "needs window.coupled=true"),
        (dict(amax=0.0), "window.amax=0.0 must be a number in \\(0, 1\\]"),
        (dict(amax=1.5), "window.amax=1.5"),
        (dict(amax=float("nan")), "window.amax=nan"),
        (dict(amax=-0.1, consensus="global"), "window.amax=-0.1"),
        (dict(amax="big"), "window.amax='big'"),
    ],
)
def test_bad_consensus_parameters_raise(change, word):
    window = dataclasses.replace(WindowConfig(size="5"), **change)
    with pytest.raises(UserInputError, match=word):
        validate(
            OptimizerConfig(policy="gaussian", B=1.0, samples=40), window, MergeConfig(), 21, 2
        )


def test_amax_one_is_accepted():
    window = WindowConfig(size="5", consensus="global", amax=1)
    layout = validate(
        OptimizerConfig(policy="gaussian", B=1.0, samples=40), window, MergeConfig(), 21, 2
    )
    assert layout.W == 17


def test_cli_runs_the_global_consensus(tmp_path):
    """The entry point's job (in this process: `cli_helpers.run_job`) takes and keeps
    the consensus settings."""
    run_dir = tmp_path / "run"
    proc = run_job(
        [*TINY_PICK, "window.consensus=global", "window.amax=0.05", f"hydra.run.dir={run_dir}"],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    window = torch.load(run_dir / "result.pt", weights_only=True)["config"]["window"]
    assert window["consensus"] == "global" and window["amax"] == 0.05
