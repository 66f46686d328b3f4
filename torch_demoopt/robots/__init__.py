"""Robot models: the planar two-link arm of the toy example and URDF serial chains (KUKA).

`Planar2Link` is pure torch. `KinematicChain` reads a URDF (the KUKA LBR iiwa 14 ships as
`IIWA14_URDF`) and evaluates FK with its own float64-parsed kernel `ChainFK`.
`RobotSpheres` attaches collision spheres to the links (`IIWA14_SPHERES` for the iiwa),
`ik_trajectories` maps task-space paths to joints, and `BaseFrame` places a robot in the
world. The joint-space optimisation problem built from them (with the whole-arm reward of
`costs`) is `tasks.joint_problem`.
"""

from torch_demoopt.robots.chain import IIWA14_URDF, ChainFK, JointSpec, KinematicChain
from torch_demoopt.robots.frames import BaseFrame, end_effector_positions
from torch_demoopt.robots.ik import (
    ClearanceIK,
    IKResult,
    clearance_posture,
    clearance_postures,
    ik_trajectories,
    nominal_configuration,
    solve_ik,
)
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

__all__ = [
    "BaseFrame",
    "IIWA14_SPHERES",
    "IIWA14_URDF",
    "PLANAR_LINKS",
    "ChainFK",
    "ClearanceIK",
    "IKResult",
    "JointSpec",
    "KinematicChain",
    "Planar2Link",
    "RobotSpheres",
    "SphereSpec",
    "clearance_posture",
    "clearance_postures",
    "end_effector_positions",
    "fit_spheres",
    "ik_trajectories",
    "load_sphere_spec",
    "nominal_configuration",
    "save_sphere_spec",
    "solve_ik",
]
