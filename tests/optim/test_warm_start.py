"""Warm starts (optim/warm_start.py) and the early-stopping arguments of `optimize`."""

import pytest
import torch
from toys import circle_reward, toy_demos

from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.optimize import OptimizerConfig, WindowConfig, optimize
from torch_demoopt.optim.warm_start import (
    WarmStartConfig,
    changed_windows,
    warm_start,
    window_rewards,
)
from torch_demoopt.optim.windows import Windows

DT = torch.float64
T = 25
WINDOW = WindowConfig(size="5")
CONFIG = OptimizerConfig(policy="gaussian", B=1.0, samples=80, iterations=40)


@pytest.fixture(scope="module")
def demos():
    return toy_demos(T)


@pytest.fixture(scope="module")
def converged(demos):
    """A cold run around a circle on the demo mean at t = 6."""
    center = demos.mean[6].tolist()
    reward = circle_reward(center)
    res = optimize(demos, reward, CONFIG, WINDOW, generator=torch.Generator().manual_seed(0))
    return res, reward, center


def test_unchanged_scene_changes_nothing(demos, converged):
    res, reward, _ = converged
    out = warm_start(
        res.final, demos, reward, before=reward, eta=res.eta, config=CONFIG, window=WINDOW
    )
    assert out.status == "unchanged" and out.iterations == 0
    assert not bool(out.reoptimized.any())
    assert torch.equal(out.final.mean, res.final.mean)
    assert torch.equal(out.final.covariance, res.final.covariance)


def test_reoptimising_everything_on_an_unchanged_scene_stays_within_sampling_noise(
    demos, converged
):
    """'all' windows, same scene: the change is no larger than between two cold seeds."""
    res, reward, _ = converged
    w = Windows.build(T, WINDOW.size)
    cold2 = optimize(demos, reward, CONFIG, WINDOW, generator=torch.Generator().manual_seed(1))
    noise = cold2.final.windows(w.starts, w.size).kl(res.final.windows(w.starts, w.size))
    out = warm_start(
        res.final,
        demos,
        reward,
        before=reward,
        eta=res.eta,
        config=OptimizerConfig(policy="gaussian", B=1.0, samples=80, iterations=10),
        window=WINDOW,
        warm=WarmStartConfig(reoptimize="all"),
        generator=torch.Generator().manual_seed(2),
    )
    moved = out.final.windows(w.starts, w.size).kl(res.final.windows(w.starts, w.size))
    assert out.reoptimized is None  # every window was optimised
    # sampling noise: the spread between two cold runs of different seeds
    assert float(moved.max()) <= 2 * float(noise.max())
    assert float(moved.sum()) <= 2 * float(noise.sum())


def test_windows_a_move_does_not_reach_are_reused_exactly(demos, converged):
    res, reward, center = converged
    moved_reward = circle_reward([center[0] + 0.3, center[1]])
    out = warm_start(
        res.final,
        demos,
        moved_reward,
        before=reward,
        eta=res.eta,
        config=OptimizerConfig(policy="gaussian", B=1.0, samples=80, iterations=10),
        window=WINDOW,
        generator=torch.Generator().manual_seed(3),
    )
    w = Windows.build(T, WINDOW.size)
    reopt = out.reoptimized
    assert bool(reopt.any()) and not bool(reopt.all())
    # the re-optimised windows are those whose expected reward the move changed
    before = window_rewards(res.final, reward, w)
    after = window_rewards(res.final, moved_reward, w)
    torch.testing.assert_close(reopt, (after - before).abs() > 1e-3 * after.sum().abs() + 1e-9)
    # windows sharing no step with a re-optimised one come back bit-exactly
    steps = w.steps()
    touched = torch.zeros(T, dtype=torch.bool)
    touched[steps[reopt].reshape(-1)] = True
    far = ~touched[steps].any(-1)
    assert bool(far.any())
    prev = res.final.windows(w.starts, w.size)
    assert torch.equal(out.windows.mean[far], prev.mean[far])
    assert torch.equal(out.windows.covariance[far], prev.covariance[far])
    # and the re-optimised part is not a copy
    assert not torch.equal(out.windows.mean[reopt], prev.mean[reopt])


def test_window_rewards_see_the_same_samples_in_float32_as_in_float64(demos, converged):
    # a float64 result continued by a float32 run (or on another device) must compare the
    # two scenes on the same rollouts, or every window looks changed
    res, reward, _ = converged
    w = Windows.build(T, WINDOW.size, WINDOW.stride)
    r64 = window_rewards(res.final, reward, w, seed=3)
    r32 = window_rewards(res.final.to(torch.float32), reward, w, seed=3)
    torch.testing.assert_close(r32.double(), r64, rtol=1e-4, atol=1e-4)
    assert not bool(changed_windows(r64, r32.double()).any())


def test_changed_windows_thresholds():
    before = torch.tensor([0.0, -1.0, -10.0, 0.0], dtype=DT)
    after = torch.tensor([0.0, -1.0, -10.5, -0.001], dtype=DT)
    # scale 11.5: rtol 1e-3 -> 0.0115; only the 0.5 change exceeds it
    torch.testing.assert_close(
        changed_windows(before, after, rtol=1e-3), torch.tensor([False, False, True, False])
    )
    torch.testing.assert_close(
        changed_windows(before, after, rtol=0.0, atol=0.0), torch.tensor([False, False, True, True])
    )
    with pytest.raises(UserInputError, match="window layout"):
        changed_windows(before, after[:3])


def test_time_budget_stops_after_the_first_iteration(demos, converged):
    _, reward, _ = converged
    res = optimize(demos, reward, CONFIG, WINDOW, time_budget=1e-9)
    assert res.status == "time_budget" and res.iterations == 1


def test_bad_warm_start_arguments(demos, converged):
    res, reward, _ = converged
    W = Windows.build(T, WINDOW.size).W  # noqa: N806
    with pytest.raises(UserInputError, match="one entry per window"):
        optimize(demos, reward, CONFIG, WINDOW, reoptimize=torch.ones(W + 1, dtype=torch.bool))
    with pytest.raises(UserInputError, match="bool"):
        optimize(demos, reward, CONFIG, WINDOW, reoptimize=torch.ones(W))
    with pytest.raises(UserInputError, match="eta_init"):
        optimize(demos, reward, CONFIG, WINDOW, eta_init=-torch.ones(W))
    some = torch.zeros(W, dtype=torch.bool)
    some[0] = True
    with pytest.raises(UserInputError, match="coupled"):
        optimize(demos, reward, CONFIG, WindowConfig(size="5", coupled=False), reoptimize=some)
    with pytest.raises(UserInputError, match="reoptimize"):
        warm_start(res.final, demos, reward, warm=WarmStartConfig(reoptimize="some"))
    with pytest.raises(UserInputError, match="samples"):
        warm_start(res.final, demos, reward, warm=WarmStartConfig(samples=0))
    short = fit_trajectory_gaussian(demos.sample(8, torch.Generator().manual_seed(0))[:, :11])
    with pytest.raises(UserInputError, match="same task"):
        warm_start(res.final, short, reward)
