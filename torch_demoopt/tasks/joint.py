"""A robot executing a task: the joint-space problem (seed Fig. 3.19) and task space + IK
(Fig. 3.18).

    task problem (tasks/letter.py, tasks/pick_place.py: demos, scene, distance field, goals)
      + robot (`tasks.robot_setup.build_robot`: chain, collision spheres, base pose)
      -> space=joint: `build_joint_task` -> `JointTask`: IK of every demo point, joint-space
         demo distribution, per-joint normalisation, whole-arm obstacle reward
         (tasks/joint_problem.py), plus the end-effector goal term (``robot.goal_*``,
         `demo_goal_reward`); its ProMP stage: tasks/joint_promp.py
      -> space=task: `map_task_result` maps the task-space result to joints afterwards.

The goal term and the other choices of the joint-space pipeline, with what was measured:
docs/design-notes.md, "Robots in the tasks".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.costs.obstacle import _check_number
from torch_demoopt.costs.robot_obstacle import EndEffectorGoalReward
from torch_demoopt.errors import UserInputError
from torch_demoopt.tasks.joint_problem import (
    JointSpaceProblem,
    build_joint_space_problem,
)
from torch_demoopt.tasks.letter import _as_config
from torch_demoopt.tasks.robot_setup import (
    RobotSetup,
    arm_safety_radius,
    build_robot,
    end_effector_world,
)

__all__ = [
    "JointTask",
    "build_joint_task",
    "demo_goal_reward",
    "goal_settings",
    "map_task_result",
]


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
        task_problem: what ``build_problem(cfg)`` returned.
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


def goal_settings(cfg) -> tuple[float, float]:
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
    weight, threshold = goal_settings(cfg)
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
        (`tasks.joint_problem.TaskToJoint`, `metrics.task_ik_metrics` dict).
    """
    from torch_demoopt.metrics import task_ik_metrics
    from torch_demoopt.tasks.joint_problem import task_result_to_joint, whole_arm_clearance_ik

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
