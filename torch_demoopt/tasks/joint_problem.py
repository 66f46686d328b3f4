"""Task space -> joint space: the joint-space optimisation problem (seed Sec. 3.3.2, Fig. 3.19).

Pipeline (Fig. 3.19): task-space demos (end-effector positions) -> IK of every demo point
(`ik_trajectories`, warm-started along each demo) -> joint-space demos (K, T, D) -> demo
distribution d (Sec. 3.1.1, `fit_trajectory_gaussian`) -> per-joint normalisation ->
optimisation whose reward runs FK of every collision sphere (eq. 3.2 over the whole arm).

Normalisation ("the data is normalized as in joint space small noise changes have larger
influence on the result", Sec. 3.3.2) is an affine map per joint,

    q = scale * u + offset,      u = (q - offset) / scale,

applied to trajectories pointwise and to Gaussians exactly: with A = I_T (x) diag(scale)
on the time-major flattening, mean_q = scale * mean_u + offset and Sigma_q = A Sigma_u A.
The optimiser sees u only; `JointSpaceProblem.reward_fn` un-normalises, cuts at the joint
limits (STOMP, Sec. 3.3.2) and evaluates the obstacle reward of all spheres, plus a
joint-limit proximity penalty on the uncut values.

The reverse path (Sec. 3.3.1, Fig. 3.18), optimising in task space and mapping the result
to joints afterwards, is `task_result_to_joint`: IK of the mean and of samples, with the
residuals that show where the task-space result is infeasible for the robot.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_demoopt.costs.joint_limits import (
    JointLimitReward,
    clip_to_limits,
    joint_limit_rate,
)
from torch_demoopt.costs.robot_obstacle import (
    RobotObstacleReward,
    robot_clearance,
    robot_collision_free,
)
from torch_demoopt.distributions.fit import Regularization, fit_trajectory_gaussian, smooth_prior
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots.chain import KinematicChain
from torch_demoopt.robots.frames import BaseFrame, end_effector_positions
from torch_demoopt.robots.ik import ClearanceIK, IKResult, ik_trajectories
from torch_demoopt.robots.planar import Planar2Link
from torch_demoopt.robots.spheres import RobotSpheres

__all__ = [
    "JointNormalization",
    "JointSpaceProblem",
    "TaskToJoint",
    "build_joint_space_problem",
    "task_result_to_joint",
    "whole_arm_clearance_ik",
    "whole_arm_elbow",
]

SDF = Callable[[Tensor], Tensor]


# --------------------------------------------------------------------------- normalisation


@dataclass(eq=False)
class JointNormalization:
    """Per-joint affine map ``q = scale * u + offset`` (module docstring).

    scale: (D,) [rad per normalised unit], > 0.
    offset: (D,) [rad].
    """

    scale: Tensor
    offset: Tensor

    def __post_init__(self) -> None:
        if self.scale.ndim != 1 or self.scale.shape != self.offset.shape:
            raise UserInputError(
                f"normalisation scale and offset must both be (D,), got "
                f"{tuple(self.scale.shape)} and {tuple(self.offset.shape)}."
            )
        if not bool((self.scale > 0).all() & torch.isfinite(self.scale).all()):
            raise UserInputError(f"normalisation scale must be finite and > 0, got {self.scale}.")

    @classmethod
    def from_demos(cls, q: Tensor, min_scale: float = 0.05) -> JointNormalization:
        """Centre and scale each joint by the demos' spread.

        Args:
            q: (K, T, D) joint-space demos [rad].
            min_scale: floor of the scale [rad], > 0, for joints the demos barely move.

        Returns:
            offset = mean of q over demos and time, scale = max(std over demos and time,
            min_scale): each joint's motion then spans a few units.
        """
        if q.ndim != 3:
            raise UserInputError(f"joint demos must be (K, T, D), got {tuple(q.shape)}.")
        flat = q.reshape(-1, q.shape[-1])
        scale = flat.std(0, unbiased=False).clamp(min=float(min_scale))
        return cls(scale, flat.mean(0))

    @classmethod
    def from_limits(cls, lower: Tensor, upper: Tensor) -> JointNormalization:
        """Map the limits [lower, upper] to [-1, 1] (unlimited joints: scale 1, offset 0)."""
        finite = torch.isfinite(lower) & torch.isfinite(upper)
        scale = torch.where(finite, (upper - lower) / 2, torch.ones_like(lower))
        offset = torch.where(finite, (upper + lower) / 2, torch.zeros_like(lower))
        return cls(scale, offset)

    @classmethod
    def identity(cls, D: int, dtype=torch.float64, device=None) -> JointNormalization:  # noqa: N803
        f = dict(dtype=dtype, device=device)
        return cls(torch.ones(D, **f), torch.zeros(D, **f))

    def _like(self, x: Tensor) -> tuple[Tensor, Tensor]:
        return self.scale.to(x), self.offset.to(x)

    def to_joint(self, u: Tensor) -> Tensor:
        """(..., D) normalised -> (..., D) joint angles [rad]."""
        s, o = self._like(u)
        return u * s + o

    def to_normalized(self, q: Tensor) -> Tensor:
        """(..., D) joint angles [rad] -> (..., D) normalised."""
        s, o = self._like(q)
        return (q - o) / s

    def limits_normalized(self, lower: Tensor, upper: Tensor) -> tuple[Tensor, Tensor]:
        """(D,) joint limits [rad] -> (D,) limits in normalised units (scale > 0 keeps order)."""
        return self.to_normalized(lower), self.to_normalized(upper)

    def _gaussian(self, g: TrajectoryGaussian, s: Tensor, o: Tensor) -> TrajectoryGaussian:
        a = s.repeat(g.T)  # (T*D,) diagonal of I_T (x) diag(s), time-major
        cov = g.covariance * a[:, None] * a[None, :]
        return TrajectoryGaussian(g.mean * s + o, cov)

    def gaussian_to_joint(self, g: TrajectoryGaussian) -> TrajectoryGaussian:
        """Distribution of normalised trajectories -> the same distribution in joints [rad]."""
        s, o = self._like(g.mean)
        return self._gaussian(g, s, o)

    def gaussian_to_normalized(self, g: TrajectoryGaussian) -> TrajectoryGaussian:
        """Distribution of joint trajectories [rad] -> the same in normalised units."""
        s, o = self._like(g.mean)
        return self._gaussian(g, 1.0 / s, -o / s)


# --------------------------------------------------------------------------- the problem


@dataclass(eq=False)
class JointSpaceProblem:
    """Everything a joint-space optimisation needs; hand `demo_dist` and `reward_fn` to
    `optim.optimize`, then map its result back with `joint_distribution`.

    robot, spheres: the arm and its collision spheres.
    base: pose of the robot base in the world frame of the demos and the scene.
    normalization: q = scale * u + offset.
    lower, upper: (D,) joint limits [rad].
    demos_task: (K, T, dim) the task-space demos [m], world frame.
    demos_joint: (K, T, D) their IK solutions [rad].
    ik: the IK result of the demos (residuals (K, T) [m]).
    demo_dist: d of the normalised demos, mean (T, D), covariance (T*D, T*D) — what the
        optimiser works on.
    demo_dist_joint: the same distribution in joint angles [rad].
    obstacle_reward: whole-arm reward of joint trajectories (N, T, D) [rad] -> (N, T).
    limit_reward: joint-limit penalty (N, T, D) [rad] -> (N, T), or None.
    sdf: the distance field of the obstacles [m], world frame.
    clearance_ik: the whole-arm-aware IK the demos were solved with (`ClearanceIK`, base
        frame), reused for the goal postures of the ProMP stage; None: plain IK.
    """

    robot: object
    spheres: RobotSpheres
    base: BaseFrame
    normalization: JointNormalization
    lower: Tensor
    upper: Tensor
    demos_task: Tensor
    demos_joint: Tensor
    ik: IKResult
    demo_dist: TrajectoryGaussian
    demo_dist_joint: TrajectoryGaussian
    obstacle_reward: RobotObstacleReward
    limit_reward: JointLimitReward | None
    sdf: SDF = field(repr=False)
    clearance_ik: ClearanceIK | None = field(default=None, repr=False)

    @property
    def D(self) -> int:  # noqa: N802
        return self.demos_joint.shape[-1]

    @property
    def lower_normalized(self) -> Tensor:
        return self.normalization.to_normalized(self.lower)

    @property
    def upper_normalized(self) -> Tensor:
        return self.normalization.to_normalized(self.upper)

    def to_joint(self, u: Tensor, clip: bool = True) -> Tensor:
        """(..., D) normalised -> (..., D) joint angles [rad], cut at the limits if `clip`."""
        q = self.normalization.to_joint(u)
        return clip_to_limits(q, self.lower, self.upper) if clip else q

    def project(self, u: Tensor) -> Tensor:
        """Cut normalised rollouts (N, T, D) at the joint limits (STOMP, Sec. 3.3.2).

        For an optimiser that updates from projected samples (then every mean, a convex
        combination of them, stays within the limits).
        """
        return clip_to_limits(u, self.lower_normalized.to(u), self.upper_normalized.to(u))

    def reward_fn(self, u: Tensor) -> Tensor:
        """Per-step reward of normalised trajectories.

        Args:
            u: (N, T, D) normalised joint trajectories.

        Returns:
            (N, T): obstacle reward of all spheres at the cut joint values plus the
            joint-limit penalty at the uncut ones (<= 0; pointwise in time).
        """
        q = self.normalization.to_joint(u)
        r = self.obstacle_reward(clip_to_limits(q, self.lower, self.upper))
        if self.limit_reward is not None:
            r = r + self.limit_reward(q)
        return r

    def to_task_space(self, u: Tensor, normalized: bool = True) -> Tensor:
        """End-effector positions of trajectories.

        Args:
            u: (..., T, D) normalised trajectories (or joint angles [rad] if not
                `normalized`).

        Returns:
            (..., T, dim) positions [m] in the world frame; joint values are cut at the
            limits first.
        """
        q = self.to_joint(u) if normalized else clip_to_limits(u, self.lower, self.upper)
        return self.base.to_world(end_effector_positions(self.robot, q))

    def sphere_centers(self, u: Tensor, normalized: bool = True) -> Tensor:
        """(..., D) trajectories -> (..., P, dim) world sphere centres [m] (cut at limits)."""
        q = self.to_joint(u) if normalized else clip_to_limits(u, self.lower, self.upper)
        return self.base.to_world(self.spheres.centers(q))

    def joint_distribution(self, g: TrajectoryGaussian) -> TrajectoryGaussian:
        """A distribution over normalised trajectories (e.g. ``result.final``) in joints [rad]."""
        return self.normalization.gaussian_to_joint(g)

    def evaluate(
        self, g: TrajectoryGaussian, n_samples: int = 1000, generator: torch.Generator | None = None
    ) -> dict:
        """Whole-arm metrics of a normalised distribution's samples.

        Returns:
            ``collision_free_rate`` (every sphere of every link at every step, samples cut
            at the limits as executed), ``joint_limit_rate`` (uncut samples within the
            limits), ``ee_mean`` (T, dim) end-effector path of the mean [m].
        """
        with torch.no_grad():
            u = g.sample(n_samples, generator)
            q_raw = self.normalization.to_joint(u)
            q = clip_to_limits(q_raw, self.lower, self.upper)
            free = robot_collision_free(q, self.spheres, self.base.sdf_in_base(self.sdf))
            return {
                "collision_free_rate": float(free.double().mean()),
                "joint_limit_rate": joint_limit_rate(q_raw, self.lower, self.upper),
                "ee_mean": self.to_task_space(g.mean),
            }


def _robot_limits(robot, like: Tensor) -> tuple[Tensor, Tensor]:
    lo, hi = robot.limits
    return lo.to(like), hi.to(like)


def build_joint_space_problem(
    robot,
    demos_task: Tensor,
    spheres: RobotSpheres,
    sdf: SDF,
    safety_radius: float,
    weight: float = 100.0,
    q0: Tensor | None = None,
    regularization: Regularization | None = None,
    normalization: str = "demos",
    limit_margin: float | None = 0.05,
    limit_weight: float = 100.0,
    self_collision_weight: float = 0.0,
    max_ik_residual: float | None = 1e-3,
    orientation: Tensor | None = None,
    generator: torch.Generator | None = None,
    min_joint_std: float = 0.01,
    base=None,
    clearance_goal: float | None = None,
) -> JointSpaceProblem:
    """IK the demos, fit d in joint space, normalise, and build the whole-arm reward.

    Args:
        robot: `KinematicChain` or `Planar2Link`.
        demos_task: (K, T, 3) ((K, T, 2) planar) end-effector demos [m], world frame.
        spheres: collision spheres of `robot`.
        sdf: signed distance (..., dim) [m] -> (...) [m] of the obstacles, world frame.
        safety_radius: eps of eq. 3.2 [m], > 0.
        weight: obstacle reward per step and sphere at contact.
        q0: (D,) or (K, D) IK start of each demo's first point [rad]; default the middle
            of the limits (chain) / 0 (planar branch choice).
        regularization: how d is regularised (`fit_trajectory_gaussian`), in joint space.
        normalization: ``"demos"`` (centre and scale by the demos' spread), ``"limits"``
            (limits -> [-1, 1]) or ``"none"``.
        limit_margin: band inside the limits penalised by `JointLimitReward` [rad]; None
            switches the penalty off (the cut before FK stays).
        limit_weight: penalty per step and joint at a limit.
        self_collision_weight: weight of the self-collision term (0: off).
        max_ik_residual: largest accepted IK error of a demo point [m]; None accepts all.
        orientation: (3, 3) or (K, T, 3, 3) end-effector orientation R_world_ee to hold
            (chain only).
        generator: randomness of the IK restarts.
        min_joint_std: smallest standard deviation of d per joint [rad], time-averaged.
            Position-only IK of a redundant arm leaves some joints (the iiwa's A7, which
            does not move the flange position) with no variance across the demos, which
            makes d singular; such joints get the missing variance as a smooth-in-time
            prior (`distributions.fit.smooth_prior`, length scale of `regularization`),
            so they may still move smoothly. 0 switches this off.
        base: where the robot stands in the world: None (world = base frame), a (dim,)
            base position [m], a (dim+1, dim+1) homogeneous T_world_base or a `BaseFrame`.
        clearance_goal: chain only: whole-arm-aware IK (`robots.ik.ClearanceIK`): the
            demos' first posture is searched, and every posture moved in the arm's null
            space, for a sphere clearance of this much [m]; None: plain IK from q0.

    Raises:
        UserInputError: bad shapes, or a demo point IK cannot reach within
            `max_ik_residual` (the message names the demo and the time step).
    """
    if not isinstance(robot, (KinematicChain, Planar2Link)):
        raise UserInputError(
            f"joint space needs a KinematicChain or Planar2Link, got {type(robot).__name__}."
        )
    if not isinstance(spheres, RobotSpheres) or spheres.robot is not robot:
        raise UserInputError("spheres must be RobotSpheres built for this same robot.")
    if not (math.isfinite(min_joint_std) and min_joint_std >= 0):
        raise UserInputError(
            f"robot.min_joint_std={min_joint_std} must be a finite number >= 0 [rad] "
            "(0: no variance floor)."
        )
    demos_task = torch.as_tensor(demos_task)
    if not demos_task.is_floating_point():
        demos_task = demos_task.to(torch.float64)
    frame = BaseFrame.make(base, spheres.dim, demos_task.dtype, demos_task.device)
    if demos_task.ndim != 3 or demos_task.shape[-1] != spheres.dim:
        raise UserInputError(
            f"demos must be (K, T, {spheres.dim}) end-effector positions [m], got "
            f"{tuple(demos_task.shape)}."
        )
    if orientation is not None:
        orientation = frame.rotation_to_base(torch.as_tensor(orientation).to(demos_task))
    sdf_base = frame.sdf_in_base(_lookup_grid(sdf))
    how = whole_arm_clearance_ik(spheres, sdf_base, clearance_goal)
    ik = ik_trajectories(
        robot,
        frame.to_base(demos_task),
        q0=q0,
        orientation=orientation,
        generator=generator,
        clearance=how,
    )
    if max_ik_residual is not None and ik.max_residual > max_ik_residual:
        k, t, res = ik.worst()
        n_bad = int((ik.residual > max_ik_residual).sum())
        raise UserInputError(
            f"IK cannot reach {n_bad} demo point(s) within {max_ik_residual} (world units: "
            f"the demos' and the robot's); the worst is demo {k}, step {t}: target "
            f"{demos_task[k, t].tolist()}, error {res:.4g}. Give the demos in the robot's "
            "units (metres for a URDF, the letters' mm for planar_2link), place the robot "
            "with base= so that they lie inside its workspace (or shift/scale them), or raise "
            "max_ik_residual."
        )
    if bool(ik.restarted.any()) and not bool(ik.restarted.all()):
        warnings.warn(
            f"IK of demo(s) {ik.restarted.nonzero().squeeze(-1).tolist()} got stuck from q0 "
            "and was re-solved from random starts; those demos may lie on another IK branch "
            "than the rest, which spreads d over both. Pass a q0 near the demos' first "
            "configuration.",
            stacklevel=2,
        )
    q = ik.q
    lower, upper = _robot_limits(robot, q)
    if normalization == "demos":
        norm = JointNormalization.from_demos(q)
    elif normalization == "limits":
        norm = JointNormalization.from_limits(lower, upper)
    elif normalization == "none":
        norm = JointNormalization.identity(q.shape[-1], q.dtype, q.device)
    else:
        raise UserInputError(
            f"normalization={normalization!r} is unknown; choose 'demos', 'limits' or 'none'."
        )
    demo_dist = _with_variance_floor(
        fit_trajectory_gaussian(norm.to_normalized(q), regularization),
        norm,
        min_joint_std,
        regularization or Regularization(),
    )
    obstacle = RobotObstacleReward(
        spheres,
        sdf_base,
        safety_radius,
        weight,
        self_collision_weight=self_collision_weight,
    )
    limit = None
    if limit_margin is not None:
        limit = JointLimitReward(lower, upper, limit_margin, limit_weight)
    return JointSpaceProblem(
        robot=robot,
        spheres=spheres,
        base=frame,
        normalization=norm,
        lower=lower,
        upper=upper,
        demos_task=demos_task,
        demos_joint=q,
        ik=ik,
        demo_dist=demo_dist,
        demo_dist_joint=norm.gaussian_to_joint(demo_dist),
        obstacle_reward=obstacle,
        limit_reward=limit,
        sdf=sdf,
        clearance_ik=how,
    )


def whole_arm_clearance_ik(
    spheres: RobotSpheres, sdf_base: SDF, goal: float | None
) -> ClearanceIK | None:
    """The whole-arm-aware IK (`robots.ik.ClearanceIK`) of a chain's spheres in a scene.

    Args:
        spheres: the arm's collision spheres.
        sdf_base: signed distance of the obstacles [m] in the robot's base frame.
        goal: sphere clearance to aim for [m]; None gives None (plain IK), as does a robot
            that is not a `KinematicChain` (the planar arm has no null space).
    """
    if goal is None or not isinstance(spheres.robot, KinematicChain):
        return None
    return ClearanceIK(lambda q: robot_clearance(q, spheres, sdf_base), goal=goal)


def whole_arm_elbow(
    spheres: RobotSpheres,
    demos_base: Tensor,
    sdf_base: SDF,
    safety_radius: float,
) -> tuple[str, dict[str, float]]:
    """The planar arm's IK branch chosen by whole-arm clearance (``robot.elbow: auto``).

    The planar arm has no null space: its only freedom is the branch, one for every demo
    and every step (so d stays smooth and correlated). Of "up" and "down", this is the
    one whose IK'd demo points the whole-arm reward penalises less: the eq. 3.2 cost
    sum_p max(eps - clearance_p, 0) over the spheres, averaged over the K T demo points
    (the cost the optimisation starts from); "up" on a tie (no obstacle near either).

    Args:
        spheres: the planar arm's collision spheres (`spheres.robot`; neither they nor the
            forward kinematics depend on the branch).
        demos_base: (K, T, 2) demo points in the base frame [world units].
        sdf_base: signed distance of the obstacles in the base frame.
        safety_radius: eps [world units].

    Returns:
        ("up" | "down", {branch: cost}).
    """
    costs = {}
    arm = spheres.robot
    for elbow in ("up", "down"):
        q = ik_trajectories(arm, demos_base, elbow=elbow).q
        clearance = robot_clearance(q, spheres, sdf_base)  # (K, T, P)
        costs[elbow] = float((safety_radius - clearance).clamp_min(0.0).sum(-1).mean())
    choice = "down" if costs["down"] < costs["up"] else "up"
    return choice, costs


def _lookup_grid(sdf: SDF) -> SDF:
    """The field the whole-arm reward interpolates: a float32 copy of a float64 grid.

    The reward looks up every sphere of every configuration (60000 points per iteration
    for the iiwa), and a float64 128^3 grid (16 MB) does not stay in the cache: trilinear
    lookups took 4 ms per iteration against 2 ms from the float32 copy (benchmarks/
    joint_space.py). float32 resolves distances to ~1e-7 of the grid's extent, far below
    its cells; the metrics (`robot_collision_free`) still read the grid as given.
    """
    from torch_demoopt.scene.grid_sdf import GridSDF

    if isinstance(sdf, GridSDF) and sdf.dtype == torch.float64:
        return sdf.to(torch.float32)
    return sdf


def _with_variance_floor(
    d: TrajectoryGaussian, norm: JointNormalization, min_std: float, reg: Regularization
) -> TrajectoryGaussian:
    """Raise each DoF's time-averaged variance of d (normalised) to (min_std / scale)^2."""
    if not min_std > 0:
        return d
    floor = (float(min_std) / norm.scale.to(d.mean)) ** 2  # (D,) normalised units
    extra = (floor - d.variance.mean(0)).clamp(min=0)  # (D,)
    if not bool((extra > 0).any()):
        return d
    prior = smooth_prior(d.T, d.D, extra, reg.lengthscale, reg.jitter)
    return TrajectoryGaussian(d.mean, d.covariance + prior)


# --------------------------------------------------------------------------- reverse path


@dataclass(eq=False)
class TaskToJoint:
    """IK of a task-space result (Sec. 3.3.1, Fig. 3.18).

    mean: IK of the mean path, q (1, T, D) [rad] and residual (1, T) [m].
    samples: IK of `n` samples, q (n, T, D) and residual (n, T) [m].
    positions: (n, T, dim) the sampled task-space trajectories [m], world frame.
    """

    mean: IKResult
    samples: IKResult
    positions: Tensor

    @property
    def ik_max_error(self) -> float:
        """Largest IK position error over the mean and all samples [m]."""
        return max(self.mean.max_residual, self.samples.max_residual)

    def reachable_rate(self, tol: float = 1e-3) -> float:
        """Fraction of sampled trajectories whose every point IK reaches within `tol` [m]."""
        return float((self.samples.residual <= tol).all(-1).double().mean())


def task_result_to_joint(
    robot,
    dist: TrajectoryGaussian,
    n_samples: int = 100,
    generator: torch.Generator | None = None,
    q0: Tensor | None = None,
    orientation: Tensor | None = None,
    base=None,
    clearance: ClearanceIK | None = None,
) -> TaskToJoint:
    """Map a task-space trajectory distribution to joints by IK of its mean and samples.

    Args:
        robot: `KinematicChain` or `Planar2Link`.
        dist: task-space distribution, mean (T, dim) [m] in the world frame.
        n_samples: trajectories sampled from `dist`.
        generator: randomness of the samples (and of the IK restarts).
        q0: (D,) IK start of the first point [rad].
        orientation: (3, 3) end-effector orientation R_world_ee to hold (chain only).
        base: the robot's base pose, as in `build_joint_space_problem`.
        clearance: whole-arm-aware IK (`ClearanceIK`, its clearance in the base frame) for
            the mean and the samples; None: plain IK.

    Returns:
        `TaskToJoint`; each IK is warm-started along its trajectory, within the limits.
    """
    frame = BaseFrame.make(base, dist.D, dist.mean.dtype, dist.mean.device)
    if orientation is not None:
        orientation = frame.rotation_to_base(torch.as_tensor(orientation).to(dist.mean))
    mean_ik = ik_trajectories(
        robot,
        frame.to_base(dist.mean[None]),
        q0=q0,
        orientation=orientation,
        generator=generator,
        clearance=clearance,
    )
    with torch.no_grad():
        x = dist.sample(n_samples, generator)  # (n, T, dim) world frame
    # start every sample from the mean's first solution, so all land on the same branch
    samples_ik = ik_trajectories(
        robot,
        frame.to_base(x),
        q0=mean_ik.q[0, 0],
        orientation=orientation,
        generator=generator,
        clearance=clearance,
    )
    return TaskToJoint(mean=mean_ik, samples=samples_ik, positions=x)
