"""Robot models: the planar two-link arm of the toy example and URDF serial chains (KUKA).

`Planar2Link` is pure torch. `KinematicChain` reads a URDF (the KUKA LBR iiwa 14 ships as
`IIWA14_URDF`) and evaluates FK with its own float64-parsed kernel `ChainFK`.
`RobotSpheres` attaches collision spheres to the links (`IIWA14_SPHERES` for the iiwa),
`ik_trajectories` maps task-space paths to joints, and `robots.joint_space` builds the
joint-space optimisation problem (`build_joint_space_problem`).

The joint-space names are loaded on first use: `robots.joint_space` builds on `costs`,
which itself imports the sphere model from here.
"""

from torch_demoopt.robots.chain import IIWA14_URDF, ChainFK, JointSpec, KinematicChain
from torch_demoopt.robots.ik import IKResult, ik_trajectories, nominal_configuration, solve_ik
from torch_demoopt.robots.planar import Planar2Link
from torch_demoopt.robots.spheres import (
    IIWA14_SPHERES,
    PLANAR_LINKS,
    RobotSpheres,
    SphereSpec,
    fit_spheres,
    load_sphere_spec,
    save_sphere_spec,
)

_JOINT_SPACE = (
    "BaseFrame",
    "JointNormalization",
    "JointSpaceProblem",
    "TaskToJoint",
    "build_joint_space_problem",
    "end_effector_positions",
    "task_result_to_joint",
)

__all__ = [
    "IIWA14_SPHERES",
    "IIWA14_URDF",
    "PLANAR_LINKS",
    "ChainFK",
    "IKResult",
    "JointSpec",
    "KinematicChain",
    "Planar2Link",
    "RobotSpheres",
    "SphereSpec",
    "fit_spheres",
    "ik_trajectories",
    "load_sphere_spec",
    "nominal_configuration",
    "save_sphere_spec",
    "solve_ik",
    *_JOINT_SPACE,
]


def __getattr__(name: str):
    if name in _JOINT_SPACE:
        from torch_demoopt.robots import joint_space

        return getattr(joint_space, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
