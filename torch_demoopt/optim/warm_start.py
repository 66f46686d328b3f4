"""Warm starts: re-optimise a previous result for a changed scene, window by window.

The seed computes every workspace from scratch (2-5 minutes, section 4.3.3) and names
re-optimisation for moving obstacles as future work (chapter 5). Because the modified REPS
of eqs. 3.3-3.23 works per window, a change of the scene only needs the windows whose
reward it changes:

1. **Which windows changed.** The previous distribution q is sampled with a fixed seed
   (`WarmStartConfig.samples`, `.seed`); every window's expected reward (the sum of the
   per-step rewards over its steps, averaged over the samples) is computed under the old
   and the new reward. With the same samples the two agree *exactly* where the scene did
   not change, so no sampling noise enters the decision. A window changed when its
   expected reward moved by more than ``rtol`` times the larger total expected penalty of
   the two scenes, plus ``atol``.
2. **Re-optimise only those** (`optimize(init=q, eta_init=eta, reoptimize=changed)`):
   the kept windows enter every consensus step unchanged (boundary conditions), and the
   kept windows that share no step with a changed one are returned bit-exactly.

The old reward comes either as a callable (the online loop keeps the previous scene) or as
the per-window rewards stored in ``result.pt`` under ``"warm_start"`` (the CLI's
``init=path/to/result.pt``), computed there with the same seed and sample count.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizationResult,
    OptimizerConfig,
    RewardFn,
    WindowConfig,
    optimize,
    validate,
)
from torch_demoopt.optim.windows import Windows

REOPTIMIZE = ("changed", "all")


@dataclass
class WarmStartConfig:
    """How a warm start decides what to re-optimise (Hydra keys ``warm_start.*``).

    reoptimize: "changed" (only windows whose expected reward changed) or "all".
    rtol, atol: a window changed when |R_new - R_old| > rtol * max(|R_old|, |R_new|) + atol,
        R the total expected reward of the trajectory, per window its share.
    samples, seed: the samples of the previous distribution the rewards are averaged over.
    settle_kl: the online loop keeps re-optimising a window while its last update moved it
        by more than this KL(new || old) [nats], so a window the obstacle released keeps
        relaxing towards the demonstrations until it stops moving (tasks/online.py).
    """

    reoptimize: str = "changed"
    rtol: float = 1e-3
    atol: float = 1e-9
    samples: int = 200
    seed: int = 0
    settle_kl: float = 0.05

    def validate(self) -> None:
        if self.reoptimize not in REOPTIMIZE:
            raise UserInputError(
                f"warm_start.reoptimize={self.reoptimize!r} is unknown; choose one of "
                f"{list(REOPTIMIZE)}"
            )
        if not (math.isfinite(self.rtol) and self.rtol >= 0 and math.isfinite(self.atol)):
            raise UserInputError("warm_start.rtol and warm_start.atol must be finite and >= 0")
        if self.atol < 0:
            raise UserInputError(f"warm_start.atol={self.atol} must be >= 0")
        if not (math.isfinite(self.settle_kl) and self.settle_kl >= 0):
            raise UserInputError(f"warm_start.settle_kl={self.settle_kl} must be finite and >= 0")
        if self.samples < 1:
            raise UserInputError(f"warm_start.samples={self.samples} must be >= 1")


def window_rewards(
    dist: TrajectoryGaussian,
    reward_fn: RewardFn,
    windows: Windows,
    samples: int = 200,
    seed: int = 0,
    project: Callable[[Tensor], Tensor] | None = None,
) -> Tensor:
    """Expected reward of every window under `dist`, on samples drawn with a fixed seed.

    Args:
        dist: mean (T, D), covariance (T*D, T*D).
        reward_fn: (N, T, D) -> (N, T) per-step rewards.
        windows: the window layout (T must match).
        samples: N.
        seed: seed of the CPU generator the samples are drawn with, in float64 and then
            cast to `dist`'s dtype and device (same seed, same distribution: the same
            samples, so two rewards are compared without noise, also when the two runs
            differ in dtype or device).
        project: optional map of the samples onto the feasible set (as in `optimize`).
    Returns:
        (W,) expected reward over each window's steps.
    """
    if windows.T != dist.T:
        raise UserInputError(f"the windows cover T={windows.T} steps, the distribution {dist.T}")
    gen = torch.Generator().manual_seed(int(seed))
    x = dist.to(torch.float64, "cpu").sample(samples, gen).to(dist.mean)  # (N, T, D)
    if project is not None:
        x = project(x)
    r = reward_fn(x)  # (N, T)
    return windows.sum_over_windows(r).mean(-1)  # (W,)


def changed_windows(
    before: Tensor, after: Tensor, rtol: float = 1e-3, atol: float = 1e-9
) -> Tensor:
    """(W,) expected window rewards under the old and the new scene -> (W,) bool changed."""
    if before.shape != after.shape:
        raise UserInputError(
            f"window rewards of the previous result have shape {tuple(before.shape)}, the new "
            f"ones {tuple(after.shape)}: the window layout differs"
        )
    scale = torch.maximum(before.sum().abs(), after.sum().abs())
    return (after - before).abs() > rtol * scale + atol


def warm_start(
    previous: TrajectoryGaussian,
    demos: TrajectoryGaussian,
    reward_fn: RewardFn,
    before: Tensor | RewardFn | None = None,
    eta: Tensor | None = None,
    config: OptimizerConfig | None = None,
    window: WindowConfig | None = None,
    merge: MergeConfig | None = None,
    warm: WarmStartConfig | None = None,
    generator: torch.Generator | None = None,
    project: Callable[[Tensor], Tensor] | None = None,
    time_budget: float | None = None,
    callback=None,
    unsettled: Tensor | None = None,
) -> OptimizationResult:
    """Re-optimise `previous` for a new reward, only in the windows the change reaches.

    Args:
        previous: the previous optimised distribution, mean (T, D), covariance (T*D, T*D).
        demos: d, the demonstration distribution it was optimised against.
        reward_fn: the new per-step reward, (N, T, D) -> (N, T).
        before: the old reward as a callable, or its (W,) expected window rewards under
            `previous` (`window_rewards` with `warm.samples`, `warm.seed`); None: every
            window is re-optimised.
        eta: (W,) the previous dual variables (None: solved from scratch).
        config, window, merge: as for `optimize`.
        warm: `WarmStartConfig`.
        generator, project, time_budget, callback: as for `optimize`.
        unsettled: (W,) bool, windows to re-optimise whether or not their reward changed
            (windows still moving after the previous update).
    Returns:
        `OptimizationResult` (`reoptimized` says which windows were optimised; status
        "unchanged" when none was).
    """
    warm = warm or WarmStartConfig()
    warm.validate()
    config = config or OptimizerConfig()
    window = window or WindowConfig()
    merge = merge or MergeConfig()
    if (previous.T, previous.D) != (demos.T, demos.D):
        raise UserInputError(
            f"the previous result has T={previous.T}, D={previous.D}; the demonstrations "
            f"T={demos.T}, D={demos.D}: warm-start from a result of the same task"
        )
    windows = validate(config, window, merge, demos.T, demos.D)
    reopt = None
    if warm.reoptimize == "changed" and before is not None:
        after = window_rewards(previous, reward_fn, windows, warm.samples, warm.seed, project)
        if callable(before):
            before = window_rewards(previous, before, windows, warm.samples, warm.seed, project)
        before = torch.as_tensor(before).to(after)
        reopt = changed_windows(before, after, warm.rtol, warm.atol)
        if unsettled is not None:
            reopt = reopt | unsettled.to(reopt.device)
    return optimize(
        demos,
        reward_fn,
        config,
        window,
        merge,
        generator=generator,
        init=previous,
        callback=callback,
        project=project,
        eta_init=eta,
        reoptimize=reopt,
        time_budget=time_budget,
    )
