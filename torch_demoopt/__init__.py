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
    pipeline/       `run` (one job, as experiments/optimize.py runs it), `compose`, `run_online`

The names a notebook needs are here:

    import torch_demoopt as tdo
    out = tdo.run(tdo.compose("task=letter", "task.shape=Worm", "window.size=11"))
    out.metrics["collision_free_rate"], out.result.final.sample(10), out.figures["samples"]

    demos = tdo.load_lasa("Worm", points=60)              # or tdo.load_demos("my.csv")
    d = tdo.fit_trajectory_gaussian(demos.positions)      # d = N(mu_D, Sigma_D)
    scene = tdo.Scene([tdo.Circle((-20.0, 5.0), 3.0)], dim=2, safety_radius=1.0)
    reward = tdo.ObstacleReward(scene.analytic_sdf, safety_radius=1.0)
    result = tdo.optimize(d, reward)                      # modified REPS, sliding windows
    promp = tdo.promp_from_distribution(result.final)     # then promp.condition(...)
    tdo.plot_samples(result.final.sample(100), scene)

`run`, `compose`, `run_online` and the plotting functions load on first use (Hydra and
matplotlib are not imported by ``import torch_demoopt``).
"""

from torch_demoopt.costs import (
    JointLimitReward,
    ObstacleReward,
    RobotObstacleReward,
    collision_free,
)
from torch_demoopt.demos import Demonstrations, lasa_shapes, load_demos, load_lasa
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
from torch_demoopt.promp import ProMP
from torch_demoopt.promp.pipeline import promp_from_distribution
from torch_demoopt.scene import Box, Circle, GridSDF, Scene, Sphere

#: name -> module of the names loaded on first use (`__getattr__`)
_LAZY = {
    "run": "torch_demoopt.pipeline",
    "compose": "torch_demoopt.pipeline",
    "run_online": "torch_demoopt.pipeline",
    "RunOutput": "torch_demoopt.pipeline",
    "make_figures": "torch_demoopt.viz",
    "plot_demos": "torch_demoopt.viz",
    "plot_samples": "torch_demoopt.viz",
    "plot_dofs": "torch_demoopt.viz",
    "plot_curves": "torch_demoopt.viz",
    "save_figures": "torch_demoopt.viz",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'torch_demoopt' has no attribute {name!r}")


__all__ = [
    "Box",
    "Circle",
    "Demonstrations",
    "GridSDF",
    "JointLimitReward",
    "MergeConfig",
    "ObstacleReward",
    "OptimizationResult",
    "OptimizerConfig",
    "ProMP",
    "Regularization",
    "RobotObstacleReward",
    "RunOutput",
    "Scene",
    "Sphere",
    "TrajectoryGaussian",
    "UserInputError",
    "WindowConfig",
    "collision_free",
    "compose",
    "fit_trajectory_gaussian",
    "lasa_shapes",
    "load_demos",
    "load_lasa",
    "load_result",
    "make_figures",
    "optimize",
    "plot_curves",
    "plot_demos",
    "plot_dofs",
    "plot_samples",
    "promp_from_distribution",
    "run",
    "run_online",
    "save_figures",
]
