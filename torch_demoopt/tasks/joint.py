"""A robot executing a task: joint-space problem (seed Fig. 3.19), task space + IK (Fig. 3.18).

Wires the robot of a config (``robot.*``) to a task problem (`TASKS`, tasks/letter.py and
tasks/pick_place.py, whose builders are used unchanged):

    task problem (demos in world units, scene, distance field, goals)
      + robot (planar 2-link arm, the shipped KUKA LBR iiwa 14, or any URDF chain)
      + collision spheres on every link + where the robot stands (base pose)
      -> space=joint: `JointTask`: IK of every demo point, joint-space demo distribution,
         per-joint normalisation, whole-arm obstacle reward (tasks/joint_space.py), plus
         the end-effector goal term (``robot.goal_*``, below)
      -> space=task:  the task-space result is mapped to joints afterwards
         (`tasks.joint_space.task_result_to_joint`), see experiments/optimize.py.

World units are the task's (mm for the LASA letters, m for pick-and-place); the robot's
lengths (planar link lengths, URDF offsets, sphere radii, base position) are given in the
same units. A URDF is in metres, so the URDF robots work with tasks in metres.

Standard placements (`DEFAULT_BASES`, used when ``robot.base`` / ``robot.base_rpy`` are
null); the seed does not say where its robots stood:

- letter (planar arm, mm): base at (70, -85) mm, turned +90 deg (q1 = 0 points along +y),
  to the lower right of the letters. The LASA letters lie within about +-45 mm of the
  origin, so with two 100 mm links (conf/robot/planar_2link.yaml) every letter point is
  47-174 mm from the base, inside the reachable annulus 0-200 mm and away from its
  borders (where IK is singular), and q1 stays within about +-70 deg, far from the +-180
  deg limits. Whole-arm collision forbids every tip position "behind" an obstacle as seen
  from the arm; of the placements tried on heee (8 directions around the letter x 2
  distances x 2 elbows) this one loses the least of the letter to that shadow
  (benchmarks/joint_space.md). The IK branch is conf/robot/planar_2link.yaml's
  ``elbow: auto``: the branch whose IK'd demos the whole-arm reward penalises less
  (`tasks.joint_space.whole_arm_elbow`), since which one keeps link 2 off an obstacle
  depends on the letter (JShape: up; GShape, Sshape: down).
- pick_place (3-D arm, m): the iiwa's own config sets (0, -0.2, 0.3) m (the reasons are
  in conf/robot/kuka_iiwa14.yaml and "Goals in joint space" below); the task's standard
  placement, used for a user's URDF, is (0, -0.3, 0.12) m, turned +90 deg about z, i.e. on the
  demonstrator's side of the table, 0.15 m in front of its front edge (y = -0.15) on a
  pedestal 0.12 m above the table top, facing the boxes (+y). The height keeps the base
  spheres clear of the table edge; from there the ball (0.3 m away) and the boxes
  (0.8-0.84 m) are in reach. With conf/robot/kuka_iiwa14.yaml's q0 the IK'd demos stay
  >= 0.2 rad inside every joint limit and the arm >= 4 cm above the table at the grasp.
  Closer to the ball the arm must fold A4 into its limit; 5 cm farther back box 5 is out
  of reach; at the table's height behind the front edge no configuration reaches the
  boxes of setting B collision-free (the forearm lies on the wall); beside the table or
  behind the boxes the arm runs into the joint limits or the table.

Goals in joint space (ours; the seed optimises the KUKA in task space and leaves open how a
joint-space optimisation keeps the hand on its goals):

- **End-effector goal term** (``robot.goal_weight``, ``goal_threshold``, ``goal_steps``):
  the joint-space reward gets `costs.robot_obstacle.EndEffectorGoalReward` on the
  task-space demo distribution's marginals at the steps ``goal_steps`` (the KUKA's config:
  the grasp and the drop; with plain IK the grasp term collapsed D's start variance, with
  the whole-arm-aware IK below it does not), a hinge beyond ``goal_threshold``
  Mahalanobis std. The KL to the joint-space
  demos does not see the hand: on setting D the cheapest way for the arm around the box
  turned A1 by 0.4 rad and left the flange 0.34 m from the demos' end, outside their box
  line. A hinge (a penalty only outside the demos' goal region, as eq. 3.2 is one only
  inside eps) keeps the demos' spread along the boxes, so the ProMP can still be
  conditioned on any of them; a pull of the whole distribution towards d at the end
  would not help where d's own end configurations collide (B, D).
- **Re-optimising the conditioned ProMP** (``robot.refine_iterations``): conditioning
  through the linearised FK (`condition_on_end_effector`) moves the arm by the change the
  distribution finds most likely, which knows nothing of obstacles; `refine_conditioned`
  runs the optimiser again, warm-started at the conditioned distribution and with it as
  d, on the whole-arm reward plus a goal term at the conditioned goal, so that the
  result stays near the conditioned ProMP where nothing collides.
- **Whole-arm-aware IK** (``robot.clearance_ik``, issue 15; `robots.ik.ClearanceIK`): the
  demos' grasp posture comes from a clearance search over many starts and every demo
  posture is moved in the arm's null space away from the obstacles. In the ProMP stage
  each goal posture is searched the same way (`robots.ik.clearance_posture`, from the
  optimised mean's last posture). The search says whether any posture reaching the goal
  keeps the arm clear (``conditioned.box_k.reachable``).
- **A goal at the end: the demos given the goal, bent by the optimisation**
  (`transfer_deformation`, session 9). The demos' ProMP is conditioned on the clear goal
  posture in joint space (``GOAL_POSTURE_STD``), then on the end effector at the goal; the
  optimised change of the demos (mean shift and per-joint scales) is applied to it, its
  shift faded out over the second half so that the end stays the goal's; then the grasp
  at phase 0 (`held_start`), and the refinement holds both ends. Conditioning the
  optimised ProMP itself on a box several of its (pinched) end standard deviations away
  put the whole change into a few steps (setting B, boxes 1 and 5: joint jerk ratio 8.1
  and 11.0, box 1 colliding; with the transfer 1.33 and 1.08, both clear:
  docs/design-notes.md). A goal observed mid-motion (``promp.phase`` < 1) conditions the
  optimised ProMP directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from torch_demoopt.config.schema import RobotConfig
from torch_demoopt.costs.obstacle import _check_number
from torch_demoopt.costs.robot_obstacle import EndEffectorGoalReward
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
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
from torch_demoopt.tasks.joint_space import (
    JointSpaceProblem,
    build_joint_space_problem,
    whole_arm_elbow,
)
from torch_demoopt.tasks.letter import _as_config, resolve_device, resolve_dtype

__all__ = [
    "DEFAULT_BASES",
    "JointTask",
    "RobotSetup",
    "base_pose",
    "build_joint_task",
    "build_robot",
    "condition_on_end_effector",
    "end_effector_world",
    "goal_configurations",
    "held_start",
    "joint_promp_stage",
    "link_points",
    "map_task_result",
    "refine_conditioned",
    "transfer_deformation",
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
        on each branch, {"up": c, "down": c} (`tasks.joint_space.whole_arm_elbow`), the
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


@dataclass(eq=False)
class JointTask:
    """A task problem together with its joint-space problem (space=joint).

    task: the task's own problem (`LetterProblem` / `PickPlaceProblem`): demos, task-space
        demo distribution, scene, task-space reward, sdf (and goals).
    setup: the robot.
    joint: the `JointSpaceProblem` (IK of the demos, normalisation, whole-arm reward).
    goal: the end-effector goal term on joint angles [rad], or None (``robot.goal_weight``
        = 0).

    `demo_dist`, `reward_fn` and `project` are what the optimiser takes (normalised joint
    trajectories (N, T, D)); `demos`, `scene`, `sdf`, `goals` are the task's.
    """

    task: object
    setup: RobotSetup
    joint: JointSpaceProblem
    goal: EndEffectorGoalReward | None = None

    @property
    def demo_dist(self):
        return self.joint.demo_dist

    @property
    def reward_fn(self):
        """(N, T, D) normalised trajectories -> (N, T): the whole-arm reward of `joint`
        plus the goal term at the cut joint values."""
        if self.goal is None:
            return self.joint.reward_fn
        return self._reward_with_goal

    def _reward_with_goal(self, u: Tensor) -> Tensor:
        return self.joint.reward_fn(u) + self.goal(self.joint.to_joint(u))

    _reward_with_goal.pointwise = False  # the goal term knows absolute time

    @property
    def project(self):
        return self.joint.project

    @property
    def demos(self):
        return self.task.demos

    @property
    def scene(self):
        return self.task.scene

    @property
    def sdf(self):
        return self.task.sdf

    @property
    def goals(self):
        return getattr(self.task, "goals", None)


def build_joint_task(cfg, task_problem, setup: RobotSetup | None = None) -> JointTask:
    """The joint-space problem of a task: IK of its demos and the whole-arm reward.

    Args:
        cfg: the experiment `Config`. Read: robot.{normalization, limit_margin,
            limit_weight, self_collision_weight, max_ik_residual, min_joint_std},
            scene.{safety_radius, obstacle_weight}, task.regularization, seed.
        task_problem: what ``TASKS[task.name](cfg)`` returned.
        setup: the robot; default `build_robot` of `cfg`.

    Raises:
        UserInputError: demos the robot cannot reach (naming demo and step), bad settings.
    """
    cfg = _as_config(cfg)
    rc = cfg.robot
    demos = task_problem.demos.positions
    if setup is None:
        setup = build_robot(cfg, demos.shape[-1], problem=task_problem)
    g = torch.Generator(device=demos.device).manual_seed(cfg.seed)
    if not (math.isfinite(rc.max_ik_residual) and rc.max_ik_residual > 0):
        raise UserInputError(
            f"robot.max_ik_residual={rc.max_ik_residual} must be > 0 [world units]."
        )
    problem = build_joint_space_problem(
        setup.robot,
        demos,
        setup.spheres,
        task_problem.sdf,
        arm_safety_radius(cfg),
        cfg.scene.obstacle_weight,
        q0=setup.q0,
        regularization=cfg.task.regularization,
        normalization=rc.normalization,
        limit_margin=rc.limit_margin,
        limit_weight=rc.limit_weight,
        self_collision_weight=rc.self_collision_weight,
        max_ik_residual=rc.max_ik_residual,
        generator=g,
        min_joint_std=rc.min_joint_std,
        base=setup.base,
        clearance_goal=_clearance_goal(rc.clearance_ik),
    )
    goal = demo_goal_reward(cfg, demos, setup)
    return JointTask(task=task_problem, setup=setup, joint=problem, goal=goal)


def _clearance_goal(value) -> float | None:
    """robot.clearance_ik, checked: None or a clearance > 0 [world units]."""
    if value is None:
        return None
    return _check_number(value, "robot.clearance_ik [world units] (null: plain IK)", True)


def _goal_settings(cfg) -> tuple[float, float]:
    """(goal_weight, goal_threshold) of ``robot.*``, checked."""
    rc = cfg.robot
    values = [
        _check_number(getattr(rc, k), f"robot.{k}", False)
        for k in ("goal_weight", "goal_threshold")
    ]
    if values[0] > 0 and not cfg.window.coupled:
        raise UserInputError(
            f"robot.goal_weight={values[0]} needs whole trajectories in the reward, but "
            "window.coupled=false evaluates windows on their own; use window.coupled=true "
            "or robot.goal_weight=0."
        )
    return values[0], values[1]


def demo_goal_reward(cfg, demos: Tensor, setup: RobotSetup) -> EndEffectorGoalReward | None:
    """The goal term of the joint-space reward: the end effector within ``robot.goal_threshold``
    std of where the demos are at ``robot.goal_steps`` (module docstring).

    The goal region at step t is the demos' own spread there: their mean and covariance
    over the K demos (unbiased; none for K = 1), plus ``robot.goal_min_std``^2 I. Not the
    regularised demo distribution d_x: its smoothing prior carries the boxes' 0.2 m spread
    into the grasp (std 4.3 cm in x at step 0, where the demos lie within 1 cm).

    Args:
        cfg: the experiment `Config` (read: robot.goal_*, window.coupled).
        demos: (K, T, dim) demonstrated end-effector positions [world units], world frame.
        setup: the robot.

    Returns:
        `EndEffectorGoalReward` on joint angles [rad], or None when ``robot.goal_weight`` = 0.
    """
    weight, threshold = _goal_settings(cfg)
    if weight == 0:
        return None
    K, T, dim = demos.shape  # noqa: N806
    rc = cfg.robot
    floor = _check_number(rc.goal_min_std, "robot.goal_min_std [world units]", True)
    steps = rc.goal_steps
    if not isinstance(steps, (list, tuple)) or not steps:
        raise UserInputError(
            f"robot.goal_steps={steps!r} must be a non-empty list of time steps, e.g. [0, -1]."
        )
    for t in steps:
        if isinstance(t, bool) or not isinstance(t, int) or not -T <= t < T:
            raise UserInputError(
                f"robot.goal_steps={list(steps)}: {t!r} is not a time step of the T = {T} "
                f"demo points; use integers in [-{T}, {T - 1}] (-1 = the last)."
            )
    idx = [t % T for t in steps]
    x = demos[:, idx].transpose(0, 1)  # (G, K, dim)
    mean = x.mean(1)
    eye = torch.eye(dim, dtype=demos.dtype, device=demos.device)
    cov = floor**2 * eye.expand(len(idx), dim, dim)
    if K > 1:
        e = x - mean[:, None]
        cov = cov + e.transpose(1, 2) @ e / (K - 1)
    return EndEffectorGoalReward(
        lambda q: end_effector_world(setup, q),
        idx,
        mean,
        cov,
        T,
        threshold=threshold,
        weight=weight,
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


def condition_on_end_effector(
    promp,
    setup: RobotSetup,
    goal: Tensor,
    observation_std: float,
    phase: float = 1.0,
    iterations: int = 20,
    tol: float = 1e-10,
):
    """Condition a joint-space ProMP on its end effector reaching a task-space goal.

    The observation is ee(Phi_z w) = g + noise, noise ~ N(0, observation_std^2 I), with
    the forward kinematics ee linearised at the current estimate and the update iterated
    (an iterated extended Kalman update, the Gauss-Newton step of the MAP estimate): with
    H = J(q_k) Phi_z and r = g - ee(q_k) - H (mu_w - w_k),

        w_{k+1} = mu_w + K r,  K = Sigma_w H^T (H Sigma_w H^T + R)^-1,

    and finally Sigma_w' = (I - K H) Sigma_w (I - K H)^T + K R K^T (Joseph form, eq. 2.19).
    Unlike conditioning on one IK solution of g, the joint change is the one the
    distribution finds most likely (eqs. 2.16-2.19 with a non-linear observation).

    Args:
        promp: joint-space `ProMP` (D joints) [rad].
        setup: the robot (forward kinematics, Jacobian, base pose).
        goal: (dim,) end-effector goal [world units], world frame.
        observation_std: std of the observation noise [world units], > 0.
        phase: phase of the observation, 1.0 = end point.
        iterations: re-linearisations at most.
        tol: stop when the weights change by less than this [rad].

    Returns:
        the posterior `ProMP`.
    """
    from torch_demoopt.promp import ProMP

    if not (math.isfinite(observation_std) and observation_std > 0):
        raise UserInputError(f"observation_std={observation_std} must be > 0 [world units].")
    mu, S = promp.mu_w, promp.sigma_w
    z = torch.tensor([float(phase)], dtype=mu.dtype, device=mu.device)
    Phi = promp.basis_matrix(z)  # (D, D*J): q_z = Phi w
    g = torch.as_tensor(goal, dtype=mu.dtype, device=mu.device)
    R = observation_std**2 * torch.eye(g.shape[0], dtype=mu.dtype, device=mu.device)
    w = mu
    K = H = None
    for _ in range(iterations):
        q = Phi @ w
        H = world_jacobian(setup, q) @ Phi  # (dim, D*J)
        r = g - end_effector_world(setup, q) - H @ (mu - w)
        HS = H @ S
        K = torch.linalg.solve(HS @ H.T + R, HS).T  # (D*J, dim)
        w_new = mu + K @ r
        done = float((w_new - w).abs().max()) < tol
        w = w_new
        if done:
            break
    eye = torch.eye(mu.shape[0], dtype=mu.dtype, device=mu.device)
    A = eye - K @ H
    S_new = A @ S @ A.T + K @ R @ K.T
    return ProMP(promp.basis, w, 0.5 * (S_new + S_new.T), promp.sigma_y, promp.n_dofs)


def refine_conditioned(
    cfg, jt: JointTask, conditioned, goal: Tensor, generator=None, start: Tensor | None = None
):
    """Re-optimise a conditioned joint-space ProMP against the whole-arm reward (module
    docstring).

    The conditioned ProMP's trajectory distribution p_g (T steps, normalised joints) is both
    the start and the d of a short run of the optimiser (``robot.refine_iterations``
    iterations, otherwise ``optimizer.*``, ``window.*``, ``merge.*``), whose reward is the
    whole-arm obstacle and joint-limit reward plus a goal term at the last step: the end
    effector within ``robot.goal_threshold`` x ``promp.observation_std`` of `goal`, weight
    ``robot.goal_weight``. The KL to p_g keeps the result near the conditioned motion; p_g
    has no variance left in the directions that move the hand at the end, but keeps it in
    the arm's null space (the elbow), which is where it can get around an obstacle.

    Args:
        cfg: the experiment `Config`.
        jt: the `JointTask`.
        conditioned: the conditioned `ProMP` [rad].
        goal: (dim,) the goal it was conditioned on [world units], world frame.
        generator: randomness of the rollouts; default seeded with ``seed``.
        start: (dim,) where the motion starts [world units] (the grasp), held by the same
            goal term at step 0; None: the start is free.

    Returns:
        (refined `ProMP` [rad] with the stage's basis settings, `OptimizationResult`).
    """
    import dataclasses

    from torch_demoopt.optim.optimize import optimize
    from torch_demoopt.promp.pipeline import promp_from_distribution, trajectory_gaussian

    cfg = _as_config(cfg)
    n = cfg.robot.refine_iterations
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise UserInputError(f"robot.refine_iterations={n!r} must be an integer >= 1 here.")
    weight, threshold = _goal_settings(cfg)
    prob = jt.joint
    T = prob.demo_dist.T  # noqa: N806
    p_u = prob.normalization.gaussian_to_normalized(trajectory_gaussian(conditioned, T))
    g = torch.as_tensor(goal, dtype=p_u.mean.dtype, device=p_u.mean.device)
    std = float(cfg.promp.observation_std)
    eye = torch.eye(g.shape[0], dtype=g.dtype, device=g.device)
    steps, points = [T - 1], g[None]
    if start is not None:
        steps, points = [0, T - 1], torch.stack([torch.as_tensor(start).to(g), g])
    term = EndEffectorGoalReward(
        lambda q: end_effector_world(jt.setup, q),
        steps,
        points,
        (std**2 * eye).expand(len(steps), -1, -1),
        T,
        threshold=threshold,
        weight=weight,
    )

    def reward(u: Tensor) -> Tensor:
        return prob.reward_fn(u) + term(prob.to_joint(u))

    reward.pointwise = False  # the goal term knows the last step: whole trajectories only

    if generator is None:
        generator = torch.Generator(device=p_u.mean.device).manual_seed(cfg.seed)
    result = optimize(
        p_u,
        reward,
        dataclasses.replace(cfg.optimizer, iterations=n),
        cfg.window,
        cfg.merge,
        generator=generator,
        init=p_u,
        project=prob.project,
    )
    return promp_from_distribution(prob.joint_distribution(result.final), cfg.promp), result


def goal_configurations(setup: RobotSetup, goals: Tensor, q_start: Tensor) -> tuple[Tensor, Tensor]:
    """IK of task-space goals, each started from a given configuration.

    Args:
        setup: the robot.
        goals: (B, dim) goal positions of the end effector [world units].
        q_start: (D,) start configuration [rad], e.g. the last step of the optimised mean,
            so that each goal configuration lies on the same IK branch.

    Returns:
        q: (B, D) goal configurations [rad] within the limits; residual: (B,) [world units].
    """
    from torch_demoopt.robots import ik_trajectories

    goals_base = setup.base.to_base(goals.to(q_start))[:, None, :]  # (B, 1, dim)
    g = torch.Generator(device=q_start.device).manual_seed(0)
    ik = ik_trajectories(setup.robot, goals_base, q0=q_start, generator=g)
    return ik.q[:, 0], ik.residual[:, 0]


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


#: std of the joint-space observation that moves a conditioned ProMP's end onto the clear
#: goal posture before the end-effector conditioning [rad]; loose, so the arm keeps some
#: null-space variance at the goal
GOAL_POSTURE_STD = 0.01
#: farthest the goal posture may lie from the optimised mean's last posture [rad]: a goal
#: posture on a far branch made the conditioned ProMP swing the hand a metre up and back
#: (box 5 of setting D, jerk ratio 54; within 1 rad: 4.6)
GOAL_MAX_JUMP = 1.0
#: phase from which the optimised mean shift is faded out towards the end when it is
#: carried over to a new goal (`transfer_deformation`): the end belongs to the goal
GOAL_SHIFT_FADE = 0.5
#: a conditioned ProMP is re-optimised (`refine_conditioned`, about 15 s for the KUKA) only
#: when fewer than this share of REFINE_CHECK_SAMPLES samples are whole-arm collision-free
#: or within the joint limits: with the transfer, 18 of 20 boxes of settings A-D (seed 0)
#: needed none
REFINE_BELOW = 0.99
REFINE_CHECK_SAMPLES = 500


def held_start(cfg, jt: JointTask) -> Tensor | None:
    """The demos' mean start [world units] when ``robot.goal_steps`` holds step 0, else None.

    A conditioned ProMP is then conditioned on it at phase 0 as well, and its refinement
    keeps it (`refine_conditioned`): the motion starts at the grasp.
    """
    steps = cfg.robot.goal_steps or []
    if cfg.robot.goal_weight <= 0 or 0 not in [t % jt.joint.demos_task.shape[1] for t in steps]:
        return None
    return jt.task.demos.positions[:, 0].mean(0)


def _toward_clear_goal(cfg, jt: JointTask, promp, final_q, goal: Tensor):
    """`promp` conditioned (in joint space, std ``GOAL_POSTURE_STD``) on the clearest
    posture that reaches `goal` within ``GOAL_MAX_JUMP`` of the optimised mean's last
    posture (`robots.ik.clearance_posture`), and what the search found.

    Returns:
        (the ProMP, {"reachable": bool, "best_clearance": [world units], "goal_ik_error":
        [world units]}); reachable means a posture within ``robot.max_ik_residual`` of the
        goal whose spheres all keep a positive clearance exists.
    """
    from torch_demoopt.robots import clearance_posture

    prob = jt.joint
    g = torch.Generator(device=final_q.mean.device).manual_seed(cfg.seed)
    target = jt.setup.base.to_base(goal.to(final_q.mean))
    q_goal, _, res, best = clearance_posture(
        jt.setup.robot, target, final_q.mean[-1], prob.clearance_ik, g, max_jump=GOAL_MAX_JUMP
    )
    found = {
        "reachable": bool(best > 0) and float(res) <= cfg.robot.max_ik_residual,
        "best_clearance": float(best),
        "goal_ik_error": float(res),
    }
    moved = promp.condition(1.0, q_goal, sigma_obs=GOAL_POSTURE_STD**2)
    return moved, found


def transfer_deformation(goal_demos, demos, optimised, fade: float = GOAL_SHIFT_FADE):
    """The optimisation's change of the demos carried over to the demos given a new goal.

    The optimised distribution is (exactly, for the deformation policy) the push-forward of
    d by x -> mu_d + delta + a (x - mu_d) with a mean shift delta(t) and per-joint scales
    a(t) = sqrt(var_q / var_d). The same map is applied to d_g, the demos' distribution
    conditioned on the goal: N(mu_dg + delta_g, A Sigma_dg A), with the shift at the end
    faded out from phase `fade` on (a quintic smoothstep, so the motion stays three times
    differentiable), delta_g(t) = delta(t) - w(t) delta(T - 1): the end is the goal's, the
    detour around the obstacles is the optimisation's, the way to the goal the demos'.
    Conditioning the optimised distribution itself on a goal several of its (pinched)
    standard deviations away instead concentrates the change in a few steps (joint jerk
    ratio 8-11 at boxes 1 and 5 of setting B: docs/design-notes.md).

    Args:
        goal_demos: d_g, `TrajectoryGaussian` (T, D).
        demos: d, the same T and D.
        optimised: q, the same T and D.
        fade: phase in [0, 1) from which the end shift is faded out.

    Returns:
        `TrajectoryGaussian` (T, D).
    """
    T, D = demos.T, demos.D  # noqa: N806
    delta = optimised.mean - demos.mean  # (T, D)
    scale = (optimised.variance / demos.variance).sqrt().reshape(-1)  # (T*D,)
    z = (
        (torch.linspace(0.0, 1.0, T, dtype=delta.dtype, device=delta.device) - fade) / (1.0 - fade)
    ).clamp(0.0, 1.0)
    w = z**3 * (10.0 - 15.0 * z + 6.0 * z * z)  # (T,) 0 -> 1, flat at both ends
    shift = delta - w[:, None] * delta[-1]
    cov = scale[:, None] * goal_demos.covariance * scale[None, :]
    return TrajectoryGaussian.from_flat(goal_demos.flat_mean + shift.reshape(-1), cov, D)


def joint_promp_stage(cfg, jt: JointTask, final, generator: torch.Generator | None = None):
    """The ProMP stage in joint space (seed chapter 4 with a joint-space distribution).

    ProMPs of the optimised and of the demos' joint-space distributions, each conditioned
    on its end effector reaching the goals ``promp.condition_on`` (`condition_on_end_effector`,
    observation std ``promp.observation_std`` in world units, at ``promp.phase``). For a
    goal at the end (``promp.phase`` = 1) the optimised one is the demos' ProMP given the
    goal with the optimised change carried over (`transfer_deformation`, module
    docstring). With ``robot.refine_iterations`` > 0 (and ``promp.phase`` = 1) each
    conditioned optimised ProMP with fewer than ``REFINE_BELOW`` of its samples clear and
    within the limits is then re-optimised (`refine_conditioned`); its time counts into
    ``condition_seconds``.

    Args:
        cfg: the experiment `Config` (read: promp.*).
        jt: the `JointTask` (its task has goals).
        final: the optimised distribution over normalised trajectories (``result.final``).
        generator: randomness of the metric samples.

    Returns:
        (`ProMPStage` with goals in world units, {goal key: `joint_conditioned_metrics`}).
    """
    import time

    from torch_demoopt.metrics import joint_conditioned_metrics
    from torch_demoopt.promp.pipeline import (
        ProMPStage,
        check_goal_ids,
        goal_key,
        promp_from_distribution,
        trajectory_gaussian,
    )

    cfg = _as_config(cfg)
    pc = cfg.promp
    pc.validate()
    prob = jt.joint
    final_q = prob.joint_distribution(final)
    optimised = promp_from_distribution(final_q, pc)
    demos_q = prob.demo_dist_joint
    demos = promp_from_distribution(demos_q, pc)
    conditioned, demos_conditioned, chosen, cond = {}, {}, {}, {}
    elapsed = 0.0
    n_refine = cfg.robot.refine_iterations
    if isinstance(n_refine, bool) or not isinstance(n_refine, int) or n_refine < 0:
        raise UserInputError(
            f"robot.refine_iterations={n_refine!r} must be an integer >= 0 (0: off)."
        )
    # the goal term of the refinement sits at the last step; a goal observed mid-motion
    # (promp.phase < 1) is left to the conditioning alone
    refine = n_refine > 0 and float(pc.phase) == 1.0
    grasp = held_start(cfg, jt)
    reach, refined = {}, {}
    for i in check_goal_ids(pc.condition_on, jt.goals.shape[0]):
        key, goal = goal_key(i), jt.goals[i - 1]
        start = time.perf_counter()
        if float(pc.phase) == 1.0:
            # the demos given the goal (posture, then hand), with the optimised change
            # carried over (`transfer_deformation`)
            prior = demos
            if prob.clearance_ik is not None:
                prior, reach[key] = _toward_clear_goal(cfg, jt, demos, final_q, goal)
            given = condition_on_end_effector(prior, jt.setup, goal, pc.observation_std, 1.0)
            moved = transfer_deformation(trajectory_gaussian(given, final_q.T), demos_q, final_q)
            prior = promp_from_distribution(moved, pc)
        else:
            prior = optimised
        conditioned[key] = condition_on_end_effector(
            prior, jt.setup, goal, pc.observation_std, pc.phase
        )
        if grasp is not None:
            conditioned[key] = condition_on_end_effector(
                conditioned[key], jt.setup, grasp, pc.observation_std, 0.0
            )
        if refine:
            check = prob.evaluate(
                prob.normalization.gaussian_to_normalized(
                    trajectory_gaussian(conditioned[key], final_q.T)
                ),
                REFINE_CHECK_SAMPLES,
                torch.Generator(device=final_q.mean.device).manual_seed(cfg.seed),
            )
            refined[key] = (
                min(check["collision_free_rate"], check["joint_limit_rate"]) < REFINE_BELOW
            )
            if refined[key]:
                conditioned[key], _ = refine_conditioned(
                    cfg, jt, conditioned[key], goal, start=grasp
                )
        elapsed += time.perf_counter() - start
        demos_conditioned[key] = condition_on_end_effector(
            demos, jt.setup, goal, pc.observation_std, pc.phase
        )
        chosen[key] = goal
        cond[key] = joint_conditioned_metrics(
            prob,
            conditioned[key],
            demos_conditioned[key],
            goal,
            final_q.T,
            generator,
            pc.samples,
            pc.phase,
            reach.get(key),
            refined.get(key),
        )
    stage = ProMPStage(
        optimised=optimised,
        demos=demos,
        conditioned=conditioned,
        demos_conditioned=demos_conditioned,
        goals=chosen,
        condition_seconds=elapsed / max(len(chosen), 1),
    )
    return stage, cond


def map_task_result(cfg, setup: RobotSetup, final, sdf, generator: torch.Generator | None = None):
    """Space=task with a robot: IK of the optimised mean and ``robot.ik_samples`` samples
    (seed Sec. 3.3.1, Fig. 3.18) and their robot metrics; whole-arm-aware
    (`robots.ik.ClearanceIK`) with ``robot.clearance_ik`` set, as in joint space.

    Args:
        cfg: the experiment `Config` (read: robot.{ik_samples, max_ik_residual},
            scene.safety_radius).
        setup: the robot.
        final: the task-space distribution, mean (T, dim) [world units].
        sdf: the task's distance field (world frame).
        generator: randomness of the samples and the IK restarts.

    Returns:
        (`tasks.joint_space.TaskToJoint`, `metrics.task_ik_metrics` dict).
    """
    from torch_demoopt.metrics import task_ik_metrics
    from torch_demoopt.tasks.joint_space import task_result_to_joint, whole_arm_clearance_ik

    cfg = _as_config(cfg)
    n = cfg.robot.ik_samples
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise UserInputError(f"robot.ik_samples={n!r} must be an integer >= 1.")
    how = whole_arm_clearance_ik(
        setup.spheres, setup.base.sdf_in_base(sdf), _clearance_goal(cfg.robot.clearance_ik)
    )
    mapped = task_result_to_joint(
        setup.robot,
        final,
        n_samples=n,
        generator=generator,
        q0=setup.q0,
        base=setup.base,
        clearance=how,
    )
    metrics = task_ik_metrics(
        mapped,
        setup.spheres,
        setup.base.sdf_in_base(sdf),
        arm_safety_radius(cfg),
        cfg.robot.max_ik_residual,
    )
    return mapped, metrics
