"""Online re-optimisation: keep the movement primitive valid while obstacles move.

The seed optimises each workspace offline (2-5 minutes, section 4.3.3) and names moving
obstacles as future work (chapter 5). `OnlineOptimizer` keeps an optimised distribution
and its ProMP (section 2.5.2) and, on every scene update, warm-starts the modified REPS of
eqs. 3.3-3.23 from the current distribution, re-optimising only the windows whose expected
reward the change reaches (`optim.warm_start`), within a wall-clock budget per call.

One update (`OnlineOptimizer.update`):

1. the reward of the new distance field (eq. 3.2, `ObstacleReward`);
2. the warm start (`warm_start`) with the time left in the budget after a reserve for
   steps 3-4 (the longest post-processing seen so far, at least `reserve`); it returns the
   distribution whose rollouts scored best when the budget stops it;
3. the ProMP of the result (closed-form projection, `promp_from_distribution`);
4. the check: the collision-free rate of `check_samples` trajectories of the served ProMP
   against the new field, and of the ProMP conditioned on each goal.

`moving_obstacle_scenes` gives the scenes of the demo (experiments/online.py): one
primitive moving on a straight line at constant speed over the static obstacles.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from torch_demoopt.config.schema import OnlineConfig
from torch_demoopt.costs.obstacle import ObstacleReward, collision_free
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizationResult,
    OptimizerConfig,
    WindowConfig,
    optimize,
)
from torch_demoopt.optim.warm_start import WarmStartConfig, warm_start
from torch_demoopt.promp.pipeline import (
    ProMPConfig,
    condition_on_goal,
    promp_from_distribution,
    trajectory_gaussian,
)
from torch_demoopt.promp.promp import ProMP
from torch_demoopt.scene import Scene
from torch_demoopt.scene.primitives import primitive_from_dict


@dataclass
class OnlineUpdate:
    """What one `OnlineOptimizer.update` did.

    promp: the served ProMP; distribution: the optimised distribution it was fitted to.
    seconds: wall time of the whole update [s]; optimize_seconds: of the REPS part.
    iterations, status: of the warm start (status "unchanged": nothing to re-optimise).
    reoptimized: windows re-optimised (of `windows`).
    collision_free: rate of the served ProMP's samples that keep SDF > 0 at every step.
    conditioned_collision_free: goal index (1-based) -> the same for the ProMP conditioned
        on that goal.
    kl_to_demos: KL(distribution || d) [nats]; max_deviation: largest distance of the
        distribution's mean from the demo mean over time [world units].
    within_budget: seconds <= budget.
    """

    promp: ProMP
    distribution: TrajectoryGaussian
    seconds: float
    optimize_seconds: float
    iterations: int
    status: str
    reoptimized: int
    windows: int
    collision_free: float
    conditioned_collision_free: dict[int, float]
    kl_to_demos: float
    max_deviation: float
    within_budget: bool

    def summary(self) -> dict[str, Any]:
        """Plain numbers for json and TensorBoard."""
        return {
            "seconds": self.seconds,
            "optimize_seconds": self.optimize_seconds,
            "iterations": self.iterations,
            "status": self.status,
            "reoptimized_windows": self.reoptimized,
            "windows": self.windows,
            "collision_free_rate": self.collision_free,
            "conditioned_collision_free_rate": {
                f"box_{k}": v for k, v in self.conditioned_collision_free.items()
            },
            "kl_to_demos": self.kl_to_demos,
            "max_deviation": self.max_deviation,
            "within_budget": self.within_budget,
        }


class OnlineOptimizer:
    """Keeps an optimised distribution and its ProMP valid for a changing scene.

    Args:
        demos: d, mean (T, D), covariance (T*D, T*D) [world units].
        safety_radius, obstacle_weight: of the obstacle reward (eq. 3.2).
        online: `OnlineConfig` (budget, reserve, iterations, check_samples).
        optimizer, window, merge, promp, warm: the usual configs; ``optimizer.iterations``
            is replaced by ``online.iterations`` for the updates.
        goals: (G, D) goals to condition the served ProMP on (1-based indices in reports).
        generator: randomness of the optimisation and the checks.
    """

    def __init__(
        self,
        demos: TrajectoryGaussian,
        safety_radius: float,
        obstacle_weight: float = 100.0,
        online: OnlineConfig | None = None,
        optimizer: OptimizerConfig | None = None,
        window: WindowConfig | None = None,
        merge: MergeConfig | None = None,
        promp: ProMPConfig | None = None,
        warm: WarmStartConfig | None = None,
        goals: dict[int, Tensor] | None = None,
        generator: torch.Generator | None = None,
    ):
        self.online = online or OnlineConfig()
        self.online.validate()
        self.demos = demos
        self.safety_radius = safety_radius
        self.obstacle_weight = obstacle_weight
        self.optimizer = optimizer or OptimizerConfig()
        self.window = window or WindowConfig()
        self.merge = merge or MergeConfig()
        self.promp_config = promp or ProMPConfig()
        self.warm = warm or WarmStartConfig()
        self.goals = dict(goals or {})
        self.generator = generator
        self.distribution: TrajectoryGaussian | None = None
        self.eta: Tensor | None = None
        self._reward = None
        self._unsettled: Tensor | None = None
        self._post_seconds = self.online.reserve

    def reward(self, sdf) -> ObstacleReward:
        """The per-step reward (eq. 3.2) of a distance field (..., D) -> (...)."""
        return ObstacleReward(sdf, self.safety_radius, self.obstacle_weight)

    def initialize(self, sdf, config: OptimizerConfig | None = None) -> OptimizationResult:
        """Optimise offline (no budget) for the first scene, as the seed does."""
        reward = self.reward(sdf)
        result = optimize(
            self.demos,
            reward,
            config or self.optimizer,
            self.window,
            self.merge,
            generator=self.generator,
        )
        self._accept(result, reward)
        return result

    def _accept(self, result: OptimizationResult, reward) -> None:
        """Make `result` the current distribution (and its reward the one to compare to)."""
        self.distribution, self.eta, self._reward = result.final, result.eta, reward

    def update(self, sdf, spent: float = 0.0) -> OnlineUpdate:
        """Re-optimise for a new distance field within the budget; serve its ProMP.

        Args:
            sdf: callable (..., D) points -> (...) signed distance [world units] of the
                current scene (`Scene.analytic_sdf`, a `GridSDF`, ...).
            spent: seconds of this update's budget already used before the call (e.g.
                bringing the distance field up to date) [s]; counted in `seconds`.
        Returns:
            `OnlineUpdate`.
        """
        start = time.perf_counter() - spent
        reward = self.reward(sdf)
        budget = self.online.budget - max(self._post_seconds, self.online.reserve) - spent
        config = dataclasses.replace(self.optimizer, iterations=self.online.iterations)
        if self.distribution is None:
            result = optimize(
                self.demos,
                reward,
                config,
                self.window,
                self.merge,
                generator=self.generator,
                time_budget=max(budget, 0.0),
            )
        else:
            result = warm_start(
                self.distribution,
                self.demos,
                reward,
                before=self._reward,
                eta=self.eta,
                config=config,
                window=self.window,
                merge=self.merge,
                warm=self.warm,
                generator=self.generator,
                time_budget=max(budget - (time.perf_counter() - start - spent), 0.0),
                unsettled=self._unsettled,
            )
        optimized = time.perf_counter()
        if self.distribution is not None:  # windows still moving stay in the next update
            starts, size = result.window_starts.to(self.demos.mean.device), result.windows.T
            moved = result.final.windows(starts, size).kl(self.distribution.windows(starts, size))
            self._unsettled = moved > self.warm.settle_kl
        self._accept(result, reward)
        promp = promp_from_distribution(result.final, self.promp_config)
        T = self.demos.T  # noqa: N806
        served = trajectory_gaussian(promp, T)
        n = self.online.check_samples
        free = float(collision_free(served.sample(n, self.generator), sdf).double().mean())
        conditioned = {}
        for k, goal in self.goals.items():
            pc = condition_on_goal(
                promp, goal, self.promp_config.observation_std, self.promp_config.phase
            )
            x = trajectory_gaussian(pc, T).sample(n, self.generator)
            conditioned[k] = float(collision_free(x, sdf).double().mean())
        dev = (result.final.mean - self.demos.mean).norm(dim=-1).max()
        end = time.perf_counter()
        self._post_seconds = max(self._post_seconds, end - optimized)
        reopt = result.reoptimized
        n_windows = int(result.window_starts.numel())
        return OnlineUpdate(
            promp=promp,
            distribution=result.final,
            seconds=end - start,
            optimize_seconds=optimized - start - spent,
            iterations=result.iterations,
            status=result.status,
            reoptimized=n_windows if reopt is None else int(reopt.sum()),
            windows=n_windows,
            collision_free=free,
            conditioned_collision_free=conditioned,
            kl_to_demos=float(result.final.kl(self.demos)),
            max_deviation=float(dev),
            within_budget=end - start <= self.online.budget,
        )


def moving_obstacle_scenes(
    static: Sequence[dict], online: OnlineConfig, safety_radius: float
) -> tuple[Tensor, list[Scene]]:
    """The demo's scenes: `online.obstacle` moving from `path_start` to `path_end`.

    Args:
        static: obstacle dicts of the fixed scene (the table, ...).
        online: the demo's config (rate, duration, obstacle, path).
        safety_radius: of the scenes [m].
    Returns:
        times (S + 1,) [s] and one `Scene` per time, the first at t = 0.
    """
    online.validate()
    steps = max(1, round(online.duration * online.rate))
    times = torch.arange(steps + 1, dtype=torch.float64) / online.rate
    a = torch.tensor([float(v) for v in online.path_start], dtype=torch.float64)
    b = torch.tensor([float(v) for v in online.path_end], dtype=torch.float64)
    scenes = []
    for t in times.tolist():
        center = a + (b - a) * min(t / online.duration, 1.0)
        moving = {**dict(online.obstacle), "center": center.tolist()}
        primitive_from_dict(moving, 3, index=len(static))  # a clear error for a bad obstacle
        scenes.append(Scene.from_config([*static, moving], 3, safety_radius))
    return times, scenes
