"""The ProMP stage in joint space (seed chapter 4 with a robot): `joint_promp_stage`
conditions the joint-space ProMP on each goal: the clearest arm posture at the goal
(`robots.ik.clearance_postures`, all goals in one batch), the end effector on the goal
through the linearised forward kinematics (`condition_on_end_effector`), the optimisation's
change of the demos carried over (`transfer_deformation`), the grasp at the start
(`held_start`), and a re-optimisation against the whole arm where samples still collide
(`refine_conditioned`). Why each step: docs/design-notes.md, "Robots in the tasks".
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_demoopt.costs.robot_obstacle import EndEffectorGoalReward
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.tasks.joint import JointTask, goal_settings
from torch_demoopt.tasks.letter import _as_config
from torch_demoopt.tasks.robot_setup import (
    RobotSetup,
    end_effector_world,
    world_jacobian,
)

__all__ = [
    "GOAL_MAX_JUMP",
    "GOAL_POSTURE_STD",
    "GOAL_SHIFT_FADE",
    "REFINE_BELOW",
    "REFINE_CHECK_SAMPLES",
    "REFINE_DONE",
    "clear_goal_postures",
    "clears_the_arm",
    "condition_on_end_effector",
    "goal_configurations",
    "held_start",
    "joint_promp_stage",
    "refine_conditioned",
    "transfer_deformation",
]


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
    return ProMP(
        promp.basis,
        w,
        0.5 * (S_new + S_new.T),
        promp.sigma_y,
        promp.n_dofs,
        duration=promp.duration,
    )


def refine_conditioned(
    cfg, jt: JointTask, conditioned, goal: Tensor, generator=None, start: Tensor | None = None
):
    """Re-optimise a conditioned joint-space ProMP against the whole-arm reward (module
    docstring).

    The conditioned ProMP's trajectory distribution p_g (T steps, normalised joints) is both
    the start and the d of a short run of the optimiser (at most ``robot.refine_iterations``
    iterations, otherwise ``optimizer.*``, ``window.*``, ``merge.*``; with the deformation
    policy it ends at the first iterate that `clears_the_arm`), whose reward is the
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
    weight, threshold = goal_settings(cfg)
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
    # done as soon as an iterate passes the check that called for the refinement
    # (`clears_the_arm`): the least change of the conditioned motion that clears the arm
    stop = None
    if cfg.optimizer.policy == "deformation":

        def stop(q_u):
            return clears_the_arm(prob, q_u, cfg.seed, REFINE_DONE)

    result = optimize(
        p_u,
        reward,
        dataclasses.replace(cfg.optimizer, iterations=n),
        cfg.window,
        cfg.merge,
        generator=generator,
        init=p_u,
        project=prob.project,
        stop=stop,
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
#: a conditioned ProMP is re-optimised (`refine_conditioned`, 0.2-10 s for the KUKA) only
#: when fewer than this share of REFINE_CHECK_SAMPLES samples are whole-arm collision-free
#: or within the joint limits: with the transfer, 18 of 20 boxes of settings A-D (seed 0)
#: needed none
REFINE_BELOW = 0.99
REFINE_CHECK_SAMPLES = 500
#: a refinement ends at the first iterate of which this share of those samples is clear and
#: within the limits: above the share that calls for it, so that the result keeps a margin
#: (B's box 1 at seed 0: stopped at 0.99 it measured 0.986 on other samples, at 0.998 0.997)
REFINE_DONE = 0.998


def clears_the_arm(prob, g, seed: int, share: float = REFINE_BELOW) -> bool:
    """Whether at least `share` of ``REFINE_CHECK_SAMPLES`` samples of `g` (a distribution
    over `prob`'s normalised trajectories) are whole-arm collision-free and within the
    joint limits: with ``REFINE_BELOW`` the test that calls for a refinement, with
    ``REFINE_DONE`` the one that ends it."""
    check = prob.evaluate(
        g, REFINE_CHECK_SAMPLES, torch.Generator(device=g.mean.device).manual_seed(seed)
    )
    return min(check["collision_free_rate"], check["joint_limit_rate"]) >= share


def held_start(cfg, jt: JointTask) -> Tensor | None:
    """The demos' mean start [world units] when ``robot.goal_steps`` holds step 0, else None.

    A conditioned ProMP is then conditioned on it at phase 0 as well, and its refinement
    keeps it (`refine_conditioned`): the motion starts at the grasp.
    """
    steps = cfg.robot.goal_steps or []
    if cfg.robot.goal_weight <= 0 or 0 not in [t % jt.joint.demos_task.shape[1] for t in steps]:
        return None
    return jt.task.demos.positions[:, 0].mean(0)


def clear_goal_postures(cfg, jt: JointTask, final_q, goals: Tensor):
    """The clearest posture reaching each goal within ``GOAL_MAX_JUMP`` of the optimised
    mean's last posture (`robots.ik.clearance_postures`, all goals in one batch), and what
    the search found.

    Args:
        cfg: the experiment `Config` (read: seed, robot.max_ik_residual).
        jt: the `JointTask` (its problem has a `ClearanceIK`).
        final_q: the optimised distribution in joint angles [rad].
        goals: (G, dim) goal positions [world units].

    Returns:
        (G, D) postures [rad], and per goal {"reachable": bool, "best_clearance": [world
        units], "goal_ik_error": [world units]}; reachable means a posture within
        ``robot.max_ik_residual`` of the goal whose spheres all keep a positive clearance
        exists.
    """
    from torch_demoopt.robots import clearance_postures

    g = torch.Generator(device=final_q.mean.device).manual_seed(cfg.seed)
    targets = jt.setup.base.to_base(goals.to(final_q.mean))
    q_goal, _, res, best = clearance_postures(
        jt.setup.robot, targets, final_q.mean[-1], jt.joint.clearance_ik, g, max_jump=GOAL_MAX_JUMP
    )
    found = [
        {
            "reachable": bool(b > 0) and float(r) <= cfg.robot.max_ik_residual,
            "best_clearance": float(b),
            "goal_ik_error": float(r),
        }
        for b, r in zip(best, res, strict=True)
    ]
    return q_goal, found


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
    within the limits is then re-optimised (`refine_conditioned`), unless the clearance
    search found its goal out of reach; its time counts into ``condition_seconds``.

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
        blend_conditioned,
        blend_settings,
        check_blend_goals,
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
    ids = check_goal_ids(pc.condition_on, jt.goals.shape[0])
    switch = blend_settings(pc.blend, pc.phase) if pc.blend is not None else None
    if switch is not None:  # both boxes of a goal switch are conditioned on as well
        check_blend_goals(switch, jt.goals.shape[0])
        ids += [i for i in (switch["from"], switch["to"]) if i not in ids]
    postures = None
    if float(pc.phase) == 1.0 and prob.clearance_ik is not None:
        start = time.perf_counter()
        postures, found = clear_goal_postures(cfg, jt, final_q, jt.goals[[i - 1 for i in ids]])
        elapsed += time.perf_counter() - start
    for n, i in enumerate(ids):
        key, goal = goal_key(i), jt.goals[i - 1]
        start = time.perf_counter()
        if float(pc.phase) == 1.0:
            # the demos given the goal (posture, then hand), with the optimised change
            # carried over (`transfer_deformation`); the end first moved onto the clear
            # goal posture (loosely: GOAL_POSTURE_STD)
            prior = demos
            if postures is not None:
                prior = demos.condition(1.0, postures[n], sigma_obs=GOAL_POSTURE_STD**2)
                reach[key] = found[n]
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
        # a goal no clear posture reaches is not refined: no re-optimisation clears the
        # arm where the search found no clear posture (C's box 5: 9 s for 0.000 -> 0.000)
        if refine:
            refined[key] = reach.get(key, {}).get("reachable", True) and not clears_the_arm(
                prob,
                prob.normalization.gaussian_to_normalized(
                    trajectory_gaussian(conditioned[key], final_q.T)
                ),
                cfg.seed,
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
    if switch is not None:  # the goal switch, as `run_promp_stage` does in task space
        blend_conditioned(stage, switch)
    return stage, cond


def joint_blend_metrics(
    prob,
    stage,
    T: int,  # noqa: N803
    generator=None,
    n_samples: int = 1000,
    phase: float = 1.0,
):
    """metrics.json ``blend`` of the joint-space goal switch in ``stage`` (`joint_promp_stage`
    with ``promp.blend``): the settings, `joint_conditioned_metrics` of the blend against the
    demos' blend (whole arm, end effector at the target box and at the grasp) and
    ``max_step_ratio`` (`metrics.max_step_ratio`, in rad)."""
    from torch_demoopt.metrics import joint_conditioned_metrics, max_step_ratio
    from torch_demoopt.promp.pipeline import blend_key, goal_key

    settings = stage.blend
    a, b = goal_key(settings["from"]), goal_key(settings["to"])
    key = blend_key(settings)
    m = joint_conditioned_metrics(
        prob,
        stage.blended[key],
        stage.demos_blended[key],
        stage.goals[b],
        T,
        generator,
        n_samples,
        phase,
    )
    parts = [stage.conditioned[k] for k in (a, b)]
    m["max_step_ratio"] = max_step_ratio(stage.blended[key], parts, T)
    return {**settings, **m}
