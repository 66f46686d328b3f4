"""The optimisation loop on small problems with analytic rewards."""

import warnings

import pytest
import torch

from torch_demoopt.demos import smooth_1d
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.optimize import MergeConfig, OptimizerConfig, WindowConfig, optimize

DT = torch.float64


@pytest.fixture(scope="module")
def demos_2d():
    g = torch.Generator().manual_seed(0)
    t = torch.linspace(0, 1, 21, dtype=DT)
    base = torch.stack([10 * t, 5 * torch.sin(torch.pi * t)], -1)  # (T, 2)
    k = torch.randn(6, 1, 2, generator=g, dtype=DT)
    bump = torch.sin(torch.pi * t)[None, :, None]
    return base + 1.5 * k * bump + 0.05 * torch.randn(6, 21, 2, generator=g, dtype=DT)


def zero_reward(x):
    return x.new_zeros(x.shape[:-1])


def circle_reward(center, radius, eps=0.5, weight=100.0):
    c = torch.tensor(center, dtype=DT)

    def reward(x):
        dist = (x - c).norm(dim=-1) - radius
        return -weight * torch.clamp(eps - dist, min=0) / eps

    return reward


def test_no_obstacle_recovers_the_demo_distribution(demos_2d):
    """Seed Figs. 3.7-3.8: from the uncorrelated start back to d, correlations included."""
    d = fit_trajectory_gaussian(demos_2d)
    res = optimize(
        d,
        zero_reward,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=60, samples=60),
        WindowConfig(size="21"),
        generator=torch.Generator().manual_seed(0),
    )
    kl_before = float(res.initial.kl(d))
    kl_after = float(res.final.kl(d))
    assert kl_after < 1e-3 * kl_before
    corr = res.final.covariance[0:2, 2:4].diagonal() / res.final.variance[0:2].prod(0).sqrt()
    corr_d = d.covariance[0:2, 2:4].diagonal() / d.variance[0:2].prod(0).sqrt()
    torch.testing.assert_close(corr, corr_d, atol=1e-3, rtol=0)
    assert float(res.initial.covariance[0, 2]) == 0.0  # the start really was uncorrelated


def test_no_obstacle_with_windows_converges_to_the_windowed_demo_distribution(demos_2d):
    """With windows the target is the Gauss-Markov chain of d's window marginals."""
    from torch_demoopt.optim.merge import chain_merge
    from torch_demoopt.optim.windows import Windows

    d = fit_trajectory_gaussian(demos_2d)
    res = optimize(
        d,
        zero_reward,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=80, samples=60),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
    )
    w = Windows.build(d.T, 5)
    dw = d.windows(w.starts, 5)
    chain, _ = chain_merge(dw.flat_mean, dw.covariance, w, d.D)
    assert float(res.final.kl(chain)) < 1e-3 * float(res.initial.kl(chain))
    torch.testing.assert_close(res.final.variance, d.variance, rtol=1e-3, atol=0)
    assert float(res.final.kl(d)) < 1e-2 * float(res.initial.kl(d))


@pytest.mark.parametrize("coupled", [True, False])
def test_runs_and_reports(demos_2d, coupled):
    d = fit_trajectory_gaussian(demos_2d)
    res = optimize(
        d,
        circle_reward([5.0, 5.0], 1.0),
        OptimizerConfig(policy="gaussian", B=1.0, iterations=5, samples=40),
        WindowConfig(size="5", coupled=coupled),
        MergeConfig("chain"),
        generator=torch.Generator().manual_seed(0),
    )
    assert res.final.mean.shape == (21, 2) and res.final.covariance.shape == (42, 42)
    assert res.windows.mean.shape == (17, 5, 2)
    assert res.status in ("converged", "max_iterations")
    assert res.iterations == 5
    for v in res.history.values():
        assert torch.isfinite(v).all()


def test_coupled_windows_avoid_an_obstacle_on_the_demo_mean(demos_2d):
    d = fit_trajectory_gaussian(demos_2d)
    center = d.mean[10].tolist()
    reward = circle_reward(center, 1.0)
    res = optimize(
        d,
        reward,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=80, samples=150),
        WindowConfig(size="7"),
        generator=torch.Generator().manual_seed(0),
    )
    x = res.final.sample(1000, torch.Generator().manual_seed(1))
    free = ((x - torch.tensor(center, dtype=DT)).norm(dim=-1) > 1.0).all(-1).double().mean()
    x0 = d.sample(1000, torch.Generator().manual_seed(1))
    free0 = ((x0 - torch.tensor(center, dtype=DT)).norm(dim=-1) > 1.0).all(-1).double().mean()
    assert float(free0) < 0.9  # the obstacle really is in the way of the demos
    assert float(free) >= 0.98


def test_same_seed_same_result(demos_2d):
    d = fit_trajectory_gaussian(demos_2d)
    kw = dict(
        config=OptimizerConfig(policy="gaussian", B=1.0, iterations=4, samples=40),
        window=WindowConfig(size="5"),
    )
    a = optimize(
        d, circle_reward([5.0, 5.0], 1.0), generator=torch.Generator().manual_seed(7), **kw
    )
    b = optimize(
        d, circle_reward([5.0, 5.0], 1.0), generator=torch.Generator().manual_seed(7), **kw
    )
    assert torch.equal(a.final.covariance, b.final.covariance)


@pytest.mark.parametrize(
    "config,window,merge",
    [
        (OptimizerConfig(policy="gaussian", B=-1.0), WindowConfig(), MergeConfig()),
        (OptimizerConfig(policy="gaussian", B=1.0, epsilon=0.0), WindowConfig(), MergeConfig()),
        (
            OptimizerConfig(policy="gaussian", B=1.0, samples=10),
            WindowConfig(size="5"),
            MergeConfig(),
        ),
        (OptimizerConfig(policy="gaussian", B=1.0), WindowConfig(size="100"), MergeConfig()),
        (OptimizerConfig(policy="gaussian", B=1.0), WindowConfig(size="1"), MergeConfig()),
        (
            OptimizerConfig(policy="gaussian", B=1.0),
            WindowConfig(size="5"),
            MergeConfig(kind="bogus"),
        ),
        (
            OptimizerConfig(policy="gaussian", B=1.0, iterations=0),
            WindowConfig(size="5"),
            MergeConfig(),
        ),
        (
            OptimizerConfig(policy="gaussian", zeta=float("nan")),
            WindowConfig(size="5"),
            MergeConfig(),
        ),
        (OptimizerConfig(tol=float("inf")), WindowConfig(size="5"), MergeConfig()),
        (OptimizerConfig(tol=float("nan")), WindowConfig(size="5"), MergeConfig()),
        (
            OptimizerConfig(policy="gaussian", B=1.0),
            WindowConfig(size="5"),
            MergeConfig(kind="blend", mismatch=-1.0),
        ),
        (
            OptimizerConfig(policy="gaussian", B=1.0),
            WindowConfig(size="5"),
            MergeConfig(kind="blend", mismatch=float("nan")),
        ),
    ],
)
def test_bad_parameters_raise(demos_2d, config, window, merge):
    d = fit_trajectory_gaussian(demos_2d)
    with pytest.raises(UserInputError):
        optimize(d, zero_reward, config, window, merge)


@pytest.mark.parametrize(
    "case,match",
    [
        ("demos_object", "demos must be a TrajectoryGaussian"),
        ("dict_config", "config must be an OptimizerConfig"),
        ("str_window", "window must be a WindowConfig"),
        ("int_generator", "generator must be a torch.Generator"),
        ("init_other_T", "init has mean"),
        ("init_float32", "init is torch.float32"),
        ("numpy_reward", "reward_fn must return a torch.Tensor"),
        ("negative_budget", "time_budget"),
    ],
)
def test_wrong_arguments_are_named_before_any_work(demos_2d, case, match):
    from types import SimpleNamespace

    d = fit_trajectory_gaussian(demos_2d)
    args = {"demos": d, "reward_fn": zero_reward, "window": WindowConfig(size="5")}
    if case == "demos_object":  # what load_lasa returns, not its fitted distribution
        args["demos"] = SimpleNamespace(positions=demos_2d, T=d.T, D=d.D)
    elif case == "dict_config":
        args["config"] = {"samples": 40}
    elif case == "str_window":
        args["window"] = "5"
    elif case == "int_generator":
        args["generator"] = 0
    elif case == "init_other_T":
        args["init"] = fit_trajectory_gaussian(demos_2d[:, :-2])
    elif case == "init_float32":
        args["init"] = d.to(torch.float32)
    elif case == "numpy_reward":
        args["reward_fn"] = lambda x: zero_reward(x).numpy()
    elif case == "negative_budget":
        args["time_budget"] = -1.0
    with pytest.raises(UserInputError, match=match):
        optimize(**args)


def test_a_result_prints_in_one_line(demos_2d):
    d = fit_trajectory_gaussian(demos_2d)
    res = optimize(
        d,
        zero_reward,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=2, samples=40),
        WindowConfig("5"),
    )
    text = repr(res)
    assert len(text) < 200 and "\n" not in text
    assert f"iterations={res.iterations}" in text and "status=" in text


def test_one_dimensional_demos_work():
    demos = smooth_1d(5, 15, torch.Generator().manual_seed(0))
    d = fit_trajectory_gaussian(demos.positions)
    res = optimize(
        d,
        zero_reward,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=5, samples=20),
        WindowConfig(size="3/15"),
        generator=torch.Generator().manual_seed(0),
    )
    assert res.final.mean.shape == (15, 1)


def test_project_hook_keeps_every_rollout_feasible(demos_2d):
    d = fit_trajectory_gaussian(demos_2d)
    seen = []

    def clip(x):
        return x.clamp(max=4.0)

    def reward(x):
        seen.append(float(x.max()))
        return zero_reward(x)

    res = optimize(
        d,
        reward,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=5, samples=40),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
        project=clip,
    )
    assert max(seen) <= 4.0
    assert float(d.mean.max()) > 4.0  # the clip really acts on this problem
    assert res.iterations == 5


def test_an_unavoidable_obstacle_ends_infeasible(demos_2d):
    d = fit_trajectory_gaussian(demos_2d)
    # a huge circle over the whole workspace: no rollout can be free of it
    with pytest.warns(UserWarning, match="every step of every rollout is penalised"):
        res = optimize(
            d,
            circle_reward([5.0, 2.0], 100.0),
            OptimizerConfig(policy="gaussian", B=1.0, iterations=5, samples=40),
            WindowConfig(size="5"),
            generator=torch.Generator().manual_seed(0),
        )
    assert res.status == "infeasible"
    assert torch.all(res.history["reward/free_fraction"] == 0)
    assert torch.isfinite(res.final.covariance).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a reward that is zero somewhere: no warning
        ok = optimize(
            d,
            zero_reward,
            OptimizerConfig(policy="gaussian", B=1.0, iterations=5, samples=40),
            WindowConfig(size="5"),
            generator=torch.Generator().manual_seed(0),
        )
    assert ok.status != "infeasible"


def test_an_infeasible_run_returns_the_best_distribution_found(demos_2d):
    """A penalty that grows with every call: the first policy is the best one found."""
    d = fit_trajectory_gaussian(demos_2d)
    calls = [0]

    def worsening(x):
        calls[0] += 1
        return -float(calls[0]) * x.new_ones(x.shape[:-1])

    with pytest.warns(UserWarning, match="penalised"):
        res = optimize(
            d,
            worsening,
            OptimizerConfig(policy="gaussian", B=1.0, iterations=6, samples=40),
            WindowConfig(size="5"),
            generator=torch.Generator().manual_seed(0),
        )
    assert res.status == "infeasible"
    start = res.initial.windows(res.window_starts, 5)
    torch.testing.assert_close(res.windows.covariance, start.covariance)
    torch.testing.assert_close(res.windows.mean, start.mean)


@pytest.mark.parametrize("policy", ["deformation", "gaussian"])
def test_progress_bar_stays_off_when_stderr_is_not_a_terminal(demos_2d, capsys, policy):
    """A run piped to a file must not fill it with one endless progress-bar line."""
    d = fit_trajectory_gaussian(demos_2d)
    optimize(
        d,
        circle_reward([0.5, 0.6], 0.1),
        OptimizerConfig(policy=policy, iterations=3),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
        progress=True,
    )
    captured = capsys.readouterr()
    assert "REPS" not in captured.err and "it/s" not in captured.err
