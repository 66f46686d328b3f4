"""The robot of a config (``robot.*``) placed at a task: `build_robot` gives a `RobotSetup`
(the chain: planar 2-link arm, the shipped KUKA LBR iiwa 14 or any URDF; its collision
spheres on every link; where it stands, `base_pose` / `DEFAULT_BASES`; its joint limits
and IK start), and the link geometry the figures and the ProMP stage use
(`link_points`, `end_effector_world`, `world_jacobian`).

World units are the task's (mm for the LASA letters, m for pick-and-place); the robot's
lengths (planar link lengths, URDF offsets, sphere radii, base position) are given in the
same units. Why the standard placements are where they are: docs/design-notes.md, "Robots
in the tasks".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from torch_demoopt.config.schema import RobotConfig
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import (
    IIWA14_SPHERES,
    IIWA14_URDF,
    KinematicChain,
    Planar2Link,
    RobotSpheres,
    fit_spheres,
)
from torch_demoopt.robots.frames import BaseFrame, end_effector_positions
from torch_demoopt.tasks.joint_problem import (
    whole_arm_elbow,
)
from torch_demoopt.tasks.letter import _as_config, resolve_device, resolve_dtype

__all__ = [
    "DEFAULT_BASES",
    "RobotSetup",
    "arm_safety_radius",
    "base_pose",
    "build_robot",
    "end_effector_world",
    "link_points",
    "world_jacobian",
]

#: task name -> (base position [world units], base roll-pitch-yaw [rad]); module docstring
DEFAULT_BASES = {
    "letter": ((70.0, -85.0), (math.pi / 2,)),
    "pick_place": ((0.0, -0.3, 0.12), (0.0, 0.0, math.pi / 2)),
}


@dataclass(eq=False)
class RobotSetup:
    """The robot of a config, ready for a task.

    name: robot.name ("planar_2link", "kuka_iiwa14", "urdf").
    robot: `Planar2Link` or `KinematicChain`.
    spheres: its collision spheres.
    base: pose of the base in the world frame.
    q0: (D,) IK start [rad], or None (the robot's default).
    dim: 2 (planar) or 3.
    elbow_costs: planar arm with ``robot.elbow: auto``: the whole-arm cost of the demos
        on each branch, {"up": c, "down": c} (`tasks.joint_problem.whole_arm_elbow`), the
        chosen one in ``robot.elbow``; else None.
    """

    name: str
    robot: object
    spheres: RobotSpheres
    base: BaseFrame
    q0: Tensor | None
    dim: int
    elbow_costs: dict | None = None

    @property
    def joint_names(self) -> list[str]:
        return list(self.robot.joint_names)

    @property
    def limits(self) -> tuple[Tensor, Tensor]:
        lo, hi = self.robot.limits
        return lo.to(self.base.translation), hi.to(self.base.translation)

    def T_world_base(self) -> Tensor:  # noqa: N802
        """(dim+1, dim+1) homogeneous pose of the base in the world."""
        d = self.dim
        T = torch.eye(d + 1, dtype=self.base.rotation.dtype, device=self.base.rotation.device)
        T[:d, :d] = self.base.rotation
        T[:d, d] = self.base.translation
        return T

    def state_dict(self) -> dict:
        """Plain data describing the robot (stored in result.pt)."""
        lo, hi = self.limits
        return {
            "name": self.name,
            "joint_names": self.joint_names,
            "T_world_base": self.T_world_base().detach().cpu(),
            "lower": lo.detach().cpu(),
            "upper": hi.detach().cpu(),
            "sphere_links": self.spheres.sphere_links,
            "sphere_offsets": self.spheres.offsets.clone(),
            "sphere_radii": self.spheres.radii.clone(),
        }


def _numbers(value, what: str) -> list[float]:
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise UserInputError(f"{what} must be a list of numbers, got {value!r}.") from None
    if not all(math.isfinite(v) for v in out):
        raise UserInputError(f"{what} must be finite, got {value!r}.")
    return out


def _rpy_matrix(rpy: list[float], dtype, device) -> Tensor:
    r, p, y = rpy
    f = dict(dtype=dtype, device=device)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = torch.tensor([[1, 0, 0], [0, cr, -sr], [0, sr, cr]], **f)
    ry = torch.tensor([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]], **f)
    rz = torch.tensor([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]], **f)
    return rz @ ry @ rx


def base_pose(rc: RobotConfig, task: str, dim: int, dtype=torch.float64, device=None) -> BaseFrame:
    """Pose of the robot base in the world from ``robot.base`` / ``robot.base_rpy``.

    Args:
        rc: the robot config; a null base or base_rpy takes the task's `DEFAULT_BASES` entry.
        task: task name (for the default placement).
        dim: 2 (planar: base (x, y), base_rpy [yaw] or [0, 0, yaw]) or 3.

    Raises:
        UserInputError: a base of the wrong length, or a planar rotation out of the plane.
    """
    identity = ((0.0,) * dim, (0.0,) * (1 if dim == 2 else 3))
    default_pos, default_rpy = DEFAULT_BASES.get(task, identity)
    pos = _numbers(default_pos if rc.base is None else rc.base, "robot.base")
    rpy = _numbers(default_rpy if rc.base_rpy is None else rc.base_rpy, "robot.base_rpy")
    if len(pos) != dim:
        raise UserInputError(
            f"robot.base={pos} must have {dim} numbers (the base position in the world, in "
            f"the task's units) for this {dim}-D task."
        )
    if dim == 2:
        if len(rpy) == 3 and rpy[0] == 0.0 and rpy[1] == 0.0:
            rpy = rpy[2:]
        if len(rpy) != 1:
            raise UserInputError(
                f"robot.base_rpy={rpy} must be [yaw] or [0, 0, yaw] [rad] for the planar arm."
            )
        c, s = math.cos(rpy[0]), math.sin(rpy[0])
        R = torch.tensor([[c, -s], [s, c]], dtype=dtype, device=device)
    else:
        if len(rpy) != 3:
            raise UserInputError(f"robot.base_rpy={rpy} must be [roll, pitch, yaw] [rad].")
        R = _rpy_matrix(rpy, dtype, device)
    return BaseFrame(R, torch.tensor(pos, dtype=dtype, device=device))


def arm_safety_radius(cfg) -> float:
    """eps of the whole-arm reward and metrics: ``robot.safety_radius``, else the scene's.

    Raises:
        UserInputError: robot.safety_radius not a number > 0.
    """
    value = cfg.robot.safety_radius
    if value is None:
        return float(cfg.scene.safety_radius)
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise UserInputError(f"robot.safety_radius={value!r} must be a number > 0 [m] or null.")
    return float(value)


def build_robot(cfg, dim: int, task: str | None = None, problem=None) -> RobotSetup:
    """The robot, its spheres, base pose and IK start from ``robot.*``.

    Args:
        cfg: the experiment `Config` (or a composed DictConfig). Read: robot.*, task.name,
            dtype, device.
        dim: the task's dimension (2 or 3); the robot must match it.
        task: task name for the default base placement; default ``cfg.task.name``.
        problem: the task problem (its demos and ``sdf``); the planar arm's
            ``robot.elbow: auto`` chooses the branch by them (`whole_arm_elbow`); without
            one, auto is "up".

    Raises:
        UserInputError: robot.name none, a robot that does not fit the task's dimension, a
            missing or bad URDF, unknown ee_link, a bad sphere file, q0 of the wrong length.
    """
    cfg = _as_config(cfg)
    rc = cfg.robot
    task = cfg.task.name if task is None else task
    dtype, device = resolve_dtype(cfg.dtype), resolve_device(cfg.device)
    name = rc.name
    elbow_costs = None
    if name == "none":
        raise UserInputError("robot=none: no robot to build; choose robot=<name>.")
    if name == "planar_2link":
        if dim != 2:
            raise UserInputError(
                f"robot=planar_2link moves in a plane, but task={task} has {dim}-D positions; "
                "use robot=kuka_iiwa14 or robot=urdf for 3-D tasks."
            )
        if rc.elbow not in ("auto", "up", "down"):
            raise UserInputError(
                f"robot.elbow={rc.elbow!r} is not a branch of the planar arm; choose auto "
                "(by whole-arm clearance of the demos), up (q2 <= 0) or down (q2 >= 0)."
            )
        robot = Planar2Link(rc.l1, rc.l2, elbow="up" if rc.elbow == "auto" else rc.elbow)
        if rc.spheres:
            spheres = RobotSpheres(robot, Path(rc.spheres).expanduser())
        else:
            spheres = RobotSpheres(robot, fit_spheres(robot, rc.sphere_radius, rc.sphere_spacing))
        if rc.elbow == "auto" and problem is not None:
            frame = base_pose(rc, task, dim, dtype, device)
            choice, elbow_costs = whole_arm_elbow(
                spheres,
                frame.to_base(problem.demos.positions.to(dtype=dtype, device=device)),
                frame.sdf_in_base(problem.sdf),
                arm_safety_radius(cfg),
            )
            robot.elbow = choice
    elif name in ("kuka_iiwa14", "urdf"):
        if dim != 3:
            raise UserInputError(
                f"robot={name} is a 3-D arm, but task={task} has {dim}-D positions; use "
                "robot=planar_2link for 2-D letters."
            )
        if name == "urdf":
            if not rc.urdf:
                raise UserInputError(
                    "robot=urdf needs the file: robot.urdf=<path/to/arm.urdf> "
                    "robot.ee_link=<end-effector link>."
                )
            if not rc.ee_link:
                raise UserInputError(
                    f"robot=urdf needs the end-effector link of {rc.urdf}: "
                    "robot.ee_link=<link name>."
                )
            urdf = Path(rc.urdf).expanduser()
        else:
            urdf = Path(rc.urdf).expanduser() if rc.urdf else IIWA14_URDF
        robot = KinematicChain.from_urdf(
            urdf, rc.ee_link or "iiwa_link_ee", dtype=dtype, device=device
        )
        if rc.spheres:
            spheres = RobotSpheres(robot, Path(rc.spheres).expanduser())
        elif name == "kuka_iiwa14" and not rc.urdf:
            spheres = RobotSpheres(robot, IIWA14_SPHERES)
        else:
            spheres = RobotSpheres(robot, fit_spheres(robot, rc.sphere_radius, rc.sphere_spacing))
    else:
        raise UserInputError(
            f"robot.name={name!r} is unknown; choose none, planar_2link, kuka_iiwa14 or urdf."
        )
    q0 = None
    if rc.q0 is not None:
        values = _numbers(rc.q0, "robot.q0")
        if len(values) != robot.n_joints:
            raise UserInputError(
                f"robot.q0 has {len(values)} values but the robot has {robot.n_joints} joints "
                f"{list(robot.joint_names)}; give one angle [rad] per joint."
            )
        q0 = torch.tensor(values, dtype=dtype, device=device)
    base = base_pose(rc, task, dim, dtype, device)
    return RobotSetup(
        name=name,
        robot=robot,
        spheres=spheres,
        base=base,
        q0=q0,
        dim=dim,
        elbow_costs=elbow_costs,
    )


def world_jacobian(setup: RobotSetup, q: Tensor) -> Tensor:
    """Jacobian of the end-effector position in the world frame.

    Args:
        q: (..., D) joint angles [rad].

    Returns:
        (..., dim, D) [world units / rad].
    """
    robot = setup.robot
    if isinstance(robot, Planar2Link):
        J = robot.jacobian(q)  # (..., 2, 2)
    else:
        J = robot.jacobian(q)[..., :3, :]  # (..., 3, D) linear rows, base frame
    return setup.base.rotation.to(J) @ J


def link_points(setup: RobotSetup, q: Tensor) -> Tensor:
    """World positions of the link frame origins (the arm's stick figure).

    Args:
        q: (..., D) joint angles [rad].

    Returns:
        (..., L, dim): planar: base, elbow, tip; chain: every link origin root first
        (the end-effector link last).
    """
    robot = setup.robot
    if isinstance(robot, Planar2Link):
        p = robot.link_positions(q)  # (..., 3, 2)
    else:
        p = robot.link_poses(q)[..., :3, 3]  # (..., L, 3)
    return setup.base.to_world(p)


def end_effector_world(setup: RobotSetup, q: Tensor) -> Tensor:
    """(..., D) joint angles [rad] -> (..., dim) end-effector positions [world units]."""
    return setup.base.to_world(end_effector_positions(setup.robot, q))
