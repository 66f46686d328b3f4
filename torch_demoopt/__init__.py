"""torch_demoopt: demonstrations -> modified REPS over sliding windows -> movement primitives.

Where things live (the README's "Where things live" has the details):
    distributions/  trajectory Gaussians, KL (eq. 2.3), fitting d from demos
    demos/          loading and time-normalising demonstrations (npz, csv, LASA, mocap)
    optim/          REPS dual and update (reps.py), windows, merges (merge.py), the loop
    scene/          signed distance grids from primitives, meshes, point clouds
    costs/          obstacle reward (eq. 3.2), whole-arm obstacle, goal and joint-limit terms
    promp/          ProMPs (section 2.5.2): fit, condition, from a trajectory Gaussian
    robots/         planar 2-link arm, KUKA iiwa chain: FK, IK, collision spheres
    baselines/      STOMP
    tasks/          a config -> demos, scene, reward (letter, pick-and-place, joint space)
    metrics.py      the metrics.json keys
    viz/, tracking/ figures, TensorBoard
    config/         the Hydra schema (structured configs) and its checks
"""

from torch_demoopt.distributions.fit import Regularization, fit_trajectory_gaussian
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.io import load_result
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizationResult,
    OptimizerConfig,
    WindowConfig,
    optimize,
)

__all__ = [
    "MergeConfig",
    "OptimizationResult",
    "OptimizerConfig",
    "Regularization",
    "TrajectoryGaussian",
    "UserInputError",
    "WindowConfig",
    "fit_trajectory_gaussian",
    "load_result",
    "optimize",
]
