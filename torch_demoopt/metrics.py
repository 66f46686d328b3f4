"""Evaluation metrics of an optimised trajectory distribution (the keys of metrics.json).

Definitions (q = final distribution, d = demonstration distribution, eps = eps_dist of seed
eq. 3.2, S = window size in points):

- ``collision_free_rate``: fraction of `n_samples` trajectories drawn from q whose every
  point has SDF > 0.
- ``safety_free_rate``: the same with SDF > eps.
- ``kl_to_demos``: KL(q || d) over the whole trajectory [nats] (seed eq. 2.3);
  ``kl_to_demos_initial``: KL(initial policy || d).
- ``mean_max_deviation``: max_t ||mu_q(t) - mu_d(t)|| [demo units].
- ``variance_ratio_far``: mean over DoFs and over the "far" time steps of
  sigma^2_q(t) / sigma^2_d(t). A step t is *near* an obstacle when the **demo mean** is
  within eps of it, sdf(mu_d(t)) <= eps (the demo mean, not q, so that the set of steps
  compared does not depend on the result). t is *far* when |t - s| > 2 S for every near
  step s; without any near step every step is far. null when no step is far.
- ``variance_ratio_distant``: the same ratio averaged over the *distant* time steps, those
  whose **demo mean** is farther than a quarter of the demonstrations' extent from every
  obstacle surface, sdf(mu_d(t)) > 0.25 * extent, with extent = the diagonal of the
  demonstrations' axis-aligned bounding box [demo units] (of `demo_positions` (K, T, D) when
  given, else of the demo mean trajectory mu_d alone, which is smaller when the demos
  spread). Unlike ``variance_ratio_far`` the set does not depend on eps or S, only on the
  scene and the demos' size. null when no step is that far.
- ``jerk_ratio``: mean squared third difference along time of `n_samples` samples of q over
  the same for `n_samples` samples of d (null for T < 4).
- ``optimize_seconds``, ``iterations``, ``converged``, ``status``, ``merge_repaired``:
  copied from the optimisation result.
- ``warnings``: a list of strings; every value that would be NaN or inf is written as null
  with an entry here, so the file never holds NaN. Empty on a healthy run.
- ``notes``: a list of strings saying why a value is null *by definition* (no time step is
  far from the obstacles, so there is no far variance to compare; T < 4 has no jerk): not
  a problem of the run, hence not a warning.
- ``units`` (added by `torch_demoopt.run`, `metric_units`): key -> unit of its value
  (``"fraction"``, ``"nats"``, ``"m"``/``"mm"``/the demos' unit, ``"rad"``, ``"s"``,
  ``"ratio"``, ...); ``units["conditioned"]`` for the keys of each conditioned goal.

`obstacle_cost` is the per-iteration ``cost/obstacle`` of TensorBoard: the seed's eq. 3.2
cost sum_t max(eps - sdf(x_t), 0) [world units x steps], unscaled, averaged over samples.

Conditioned ProMPs (``metrics.json["conditioned"]["box_<i>"]``, tasks with goals; seed
chapter 4, `conditioned_metrics`), for the optimised distribution's ProMP conditioned on
goal g at phase z_g (promp/pipeline.py), p_g, and the demonstrations' ProMP conditioned on
the same goal, d_g, both as trajectory Gaussians at the T steps (eq. 2.15, with sigma_y):

- ``collision_free_rate`` / ``safety_free_rate``: as above, over `n_samples` samples of p_g.
- ``goal_error``: ||mean of p_g at z_g - g|| [world units].
- ``kl_to_demos``: KL(p_g || d_g) [nats]: how far the obstacles moved the motion to g from
  what the demonstrations alone would do for g (0 without obstacles, up to the optimiser's
  and the projection's error).
- ``jerk_ratio``: mean squared third difference of `n_samples` samples of p_g over the same
  for `n_samples` samples of d_g (drawn after those of p_g from the same generator); null
  without a reference d_g or for T < 4.
- ``end_std``: sqrt of the trace of p_g's covariance at z_g [world units], the remaining
  spread at the goal.

A goal switch (``promp.blend``, ``metrics.json["blend"]``, `combined_metrics`): the same keys
for the blend of the ProMPs conditioned on two boxes (p_g: the blend, d_g: the same blend of
the demos' conditioned ProMPs, g: the box it switches to), plus ``max_step_ratio``: the
largest step of the blend's mean over the largest step of the two blended means (a jump at
the switch shows as a ratio well above 1). `combined_metrics` takes any combined primitive.

Joint space (``space=joint``, `joint_metrics`, keys `JOINT_METRIC_KEYS`): q is the final
distribution in joint angles [rad] (the optimiser's normalised one mapped back, exact),
d the demos' joint-space distribution (IK of the demos), d_x the task-space one; samples
of q are cut at the joint limits where the robot is evaluated, as they would be executed.

- ``collision_free_rate`` / ``safety_free_rate``: fraction of samples for which *every
  sphere of every link* keeps a surface distance > 0 / > eps at *every* step (whole arm).
- ``joint_limit_rate``: fraction of uncut samples within the joint limits at every step
  and joint.
- ``ik_max_error``: largest IK position error of a demonstration point [world units].
- ``kl_to_demos``, ``kl_to_demos_initial``: KL(q || d), KL(initial || d) in joint space
  [nats] (equal to the optimiser's in normalised units: KL is invariant under the map).
- ``mean_max_deviation``: max_t ||mu_q(t) - mu_d(t)|| [rad]; ``variance_ratio_far``,
  ``jerk_ratio``: as above, per joint; a step is near when some sphere of the arm at the
  demos' mean configuration is within eps of an obstacle. ``variance_ratio_distant``: per
  joint, on the steps where *every* sphere of the arm at the demos' mean configuration is
  farther than 0.25 x the extent of the task-space demos (``demos_task``, [world units])
  from the obstacles (the arm's clearance in place of the point's).
- ``ee_*``: the task metrics of the end effector (forward kinematics of the samples),
  against d_x: ``ee_collision_free_rate`` / ``ee_safety_free_rate`` (the end-effector
  point alone, as in task space), ``ee_mean_max_deviation`` [world units] (the end
  effector of the mean configuration against the demos' mean path),
  ``ee_variance_ratio_far`` (sample variance of the end effector over d_x's variance, near
  = the task-space rule), ``ee_variance_ratio_distant`` (the same ratio on the steps where
  d_x's mean is farther than 0.25 x the extent of ``demos_task`` from the obstacles: the
  task-space rule on the end-effector point), ``ee_jerk_ratio``,
  ``ee_end_error`` ||ee(mu_q(T-1)) - mu_dx(T-1)|| and ``ee_start_error``
  ||ee(mu_q(0)) - mu_dx(0)|| [world units] (whether the motion still starts where the
  demonstrations do, e.g. at the grasp: the whole-arm reward can move the start when the
  demos' own start posture collides).
- the optimisation entries and ``warnings`` as above.

Conditioned in joint space (`joint_conditioned_metrics`, `JOINT_CONDITIONED_KEYS`): the
joint-space ProMP conditioned on its end effector reaching goal g at z_g
(`tasks.joint_promp.condition_on_end_effector`): whole-arm ``collision_free_rate`` /
``safety_free_rate``, ``joint_limit_rate``, ``ee_goal_error`` = ||ee(mean of p_g at z_g) -
g|| [world units], ``ee_start_error`` = ||ee(mean of p_g at 0) - mean of the demos' start||
[world units], ``kl_to_demos`` and ``jerk_ratio`` (against the demos' joint ProMP
conditioned the same way; the jerk of joint samples cut at the limits, averaged over
joints, as `joint_metrics`' ``jerk_ratio``), ``end_std`` [rad]. With whole-arm-aware IK
(``robot.clearance_ik``) the goal posture is searched by clearance first
(`robots.ik.clearance_postures`): ``reachable`` (true when a posture within
``robot.max_ik_residual`` of g keeps every sphere clear of the obstacles), its
``best_clearance`` and ``goal_ik_error`` [world units]; all three null without the search.
``refined``: whether p_g was re-optimised against the whole arm (it is when fewer than 0.99
of 500 samples are collision-free or within the joint limits, unless the goal is out of
reach; null when ``robot.refine_iterations`` = 0 or the goal is mid-motion).

Task space with a robot (`task_ik_metrics`, keys `TASK_IK_KEYS`, added to the task-space
keys): the optimised distribution's mean and ``robot.ik_samples`` samples mapped to joints
by IK (seed Fig. 3.18): ``ik_max_error`` (largest IK error over all of them [world units]),
``ik_mean_max_error`` (of the mean), ``ik_reachable_rate`` (samples IK reaches within
robot.max_ik_residual at every step), ``arm_collision_free_rate`` /
``arm_safety_free_rate`` (whole arm, IK'd samples), ``arm_mean_collision_free`` (1.0 when
the whole arm following the IK'd mean is collision-free, else 0.0).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from torch_demoopt.costs.joint_limits import clip_to_limits, joint_limit_rate
from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.costs.robot_obstacle import robot_clearance, robot_collision_free
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError

__all__ = [
    "CONDITIONED_KEYS",
    "JOINT_CONDITIONED_KEYS",
    "JOINT_METRIC_KEYS",
    "METRIC_KEYS",
    "TASK_IK_KEYS",
    "compute_metrics",
    "conditioned_metrics",
    "demo_extent",
    "far_steps",
    "joint_conditioned_metrics",
    "joint_metrics",
    "mean_squared_jerk",
    "metric_units",
    "obstacle_cost",
    "robot_obstacle_cost",
    "task_ik_metrics",
]

METRIC_KEYS = (
    "collision_free_rate",
    "safety_free_rate",
    "kl_to_demos",
    "kl_to_demos_initial",
    "mean_max_deviation",
    "variance_ratio_far",
    "variance_ratio_distant",
    "jerk_ratio",
    "optimize_seconds",
    "iterations",
    "converged",
    "status",
    "merge_repaired",
    "warnings",
    "notes",
)

CONDITIONED_KEYS = (
    "collision_free_rate",
    "safety_free_rate",
    "goal_error",
    "kl_to_demos",
    "jerk_ratio",
    "end_std",
)

JOINT_METRIC_KEYS = (
    "collision_free_rate",
    "safety_free_rate",
    "joint_limit_rate",
    "ik_max_error",
    "kl_to_demos",
    "kl_to_demos_initial",
    "mean_max_deviation",
    "variance_ratio_far",
    "variance_ratio_distant",
    "jerk_ratio",
    "ee_collision_free_rate",
    "ee_safety_free_rate",
    "ee_mean_max_deviation",
    "ee_variance_ratio_far",
    "ee_variance_ratio_distant",
    "ee_jerk_ratio",
    "ee_end_error",
    "ee_start_error",
    "optimize_seconds",
    "iterations",
    "converged",
    "status",
    "merge_repaired",
    "warnings",
    "notes",
)

JOINT_CONDITIONED_KEYS = (
    "collision_free_rate",
    "safety_free_rate",
    "joint_limit_rate",
    "ee_goal_error",
    "ee_start_error",
    "kl_to_demos",
    "jerk_ratio",
    "end_std",
    "reachable",
    "best_clearance",
    "goal_ik_error",
    "refined",
)

TASK_IK_KEYS = (
    "ik_max_error",
    "ik_mean_max_error",
    "ik_reachable_rate",
    "arm_collision_free_rate",
    "arm_safety_free_rate",
    "arm_mean_collision_free",
)


#: unit of each metric whose unit does not depend on the task ("world" and "joint" do:
#: the demos' unit, e.g. m or mm, and rad; `metric_units`)
_UNITS = {
    "collision_free_rate": "fraction",
    "safety_free_rate": "fraction",
    "joint_limit_rate": "fraction",
    "ee_collision_free_rate": "fraction",
    "ee_safety_free_rate": "fraction",
    "ik_reachable_rate": "fraction",
    "arm_collision_free_rate": "fraction",
    "arm_safety_free_rate": "fraction",
    "arm_mean_collision_free": "fraction",
    "kl_to_demos": "nats",
    "kl_to_demos_initial": "nats",
    "mean_max_deviation": "world",
    "variance_ratio_far": "ratio",
    "variance_ratio_distant": "ratio",
    "jerk_ratio": "ratio",
    "max_step_ratio": "ratio",
    "at": "phase",
    "width": "phase",
    "ee_mean_max_deviation": "world",
    "ee_variance_ratio_far": "ratio",
    "ee_variance_ratio_distant": "ratio",
    "ee_jerk_ratio": "ratio",
    "ee_end_error": "world",
    "ee_start_error": "world",
    "ee_goal_error": "world",
    "goal_error": "world",
    "end_std": "world",
    "ik_max_error": "world",
    "ik_mean_max_error": "world",
    "best_clearance": "world",
    "goal_ik_error": "world",
    "optimize_seconds": "s",
    "iterations": "count",
    "converged": "bool",
    "merge_repaired": "bool",
    "reachable": "bool",
    "refined": "bool",
    "status": "converged | max_iterations | infeasible | time_budget | unchanged",
    "demo_log_likelihood": "nats",
    "jerk": "world^2 per step^6",  # STOMP: mean squared third difference of its trajectory
    "method": "text",
    "warnings": "text",
    "notes": "text",
}


def metric_units(metrics: dict, world_unit: str, joint: bool = False) -> dict:
    """The ``units`` entry of metrics.json: key -> unit of its value.

    Args:
        metrics: the metrics (top level and ``conditioned``) as written.
        world_unit: the task-space unit (the demos' ``units``: ``"m"``, ``"mm"``, ...).
        joint: joint-space metrics, whose ``mean_max_deviation`` and conditioned
            ``end_std`` are in rad (the ``ee_*`` keys stay in `world_unit`).
    Returns:
        {key: unit} for the top-level keys, and ``"conditioned"``: {key: unit} for the
        keys of a conditioned goal; keys without a fixed unit are left out.
    """

    def unit(key: str) -> str | None:
        u = _UNITS.get(key)
        if u == "world":
            return "rad" if joint and key in ("mean_max_deviation", "end_std") else world_unit
        return None if u is None else u.replace("world", world_unit)

    out = {k: unit(k) for k in metrics if unit(k) is not None}
    cond = {}
    for m in metrics.get("conditioned", {}).values():
        cond.update({k: unit(k) for k in m if unit(k) is not None})
    if cond:
        out["conditioned"] = cond
    if isinstance(metrics.get("blend"), dict):
        out["blend"] = {k: unit(k) for k in metrics["blend"] if unit(k) is not None}
    return out


def far_steps(near: Tensor, window_size: int) -> Tensor:
    """Time steps more than two window lengths away from every near step.

    Args:
        near: (T,) bool, True where the step counts as near an obstacle.
        window_size: S [time steps].
    Returns:
        (T,) bool; all True when no step is near.
    """
    if near.dtype != torch.bool or near.dim() != 1:
        raise UserInputError(
            f"near must be a (T,) bool mask, got {near.dtype} of shape {tuple(near.shape)} "
            "(an int mask would index steps instead of selecting them)"
        )
    T = near.shape[0]  # noqa: N806
    t = torch.arange(T, device=near.device)
    s = t[near]
    if s.numel() == 0:
        return torch.ones(T, dtype=torch.bool, device=near.device)
    dist = (t[:, None] - s[None, :]).abs().amin(-1)  # (T,) steps to the closest near step
    return dist > 2 * window_size


def mean_squared_jerk(x: Tensor) -> Tensor:
    """Mean squared third difference along time.

    Args:
        x: (N, T, D) trajectories [units], T >= 4.
    Returns:
        () [units^2 / step^6], averaged over samples, T-3 differences and DoFs.
    """
    j = x[:, 3:] - 3 * x[:, 2:-1] + 3 * x[:, 1:-2] - x[:, :-3]  # (N, T-3, D)
    return j.square().mean()


DISTANT_FRACTION = 0.25  # of the demos' extent: the clearance that makes a step "distant"


def demo_extent(positions: Tensor) -> Tensor:
    """Diagonal of the axis-aligned bounding box of all points of some trajectories.

    Args:
        positions: (K, T, D) demonstrations or (T, D) one trajectory [units].
    Returns:
        () [units].
    """
    p = positions.reshape(-1, positions.shape[-1])  # (K*T, D)
    return (p.amax(0) - p.amin(0)).norm()


def _ratio_distant(
    var_q: Tensor,
    var_d: Tensor,
    clearance: Tensor,
    extent,
    name: str,
    notes: list[str],
    what: str = "the demo mean",
):
    """Mean of var_q / var_d (T, D) over the steps whose clearance (T,) [units] exceeds
    `DISTANT_FRACTION` x extent, or None with a note naming `name`."""
    distant = clearance > DISTANT_FRACTION * extent  # (T,)
    if bool(distant.any()):
        return (var_q / var_d)[distant].mean()
    notes.append(
        f"{name} is null: {what} is nowhere farther than {DISTANT_FRACTION} x the "
        f"demos' extent (= {float(DISTANT_FRACTION * extent):.4g}) from an obstacle (its "
        f"largest clearance is {float(clearance.amax()):.4g})"
    )
    return None


def obstacle_cost(
    samples: Tensor,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    T: int | None = None,  # noqa: N803
) -> float:
    """Mean eq.-3.2 cost of a batch of samples, sum_t max(eps - sdf(x_t), 0).

    Args:
        samples: (N, T, D) whole trajectories, or (W, N, S, D) window samples of
            independently optimised windows [world units].
        sdf: signed distance, (..., D) -> (...) [world units].
        safety_radius: eps [world units].
        T: trajectory length, needed for window samples.
    Returns:
        mean over samples of the whole-trajectory cost [world units]. For window samples:
        the sum over windows of the mean window cost times T / (W * S) (each step is
        counted about W * S / T times by the windows), the convention of reward/mean.
    """
    with torch.no_grad():
        c = (safety_radius - sdf(samples)).clamp(min=0).sum(-1)  # (N,) or (W, N)
        if samples.dim() == 4:
            if T is None:
                raise ValueError("obstacle_cost of window samples (W, N, S, D) needs T")
            W, _, S, _ = samples.shape  # noqa: N806
            return float(c.mean(1).sum() * T / (W * S))
        return float(c.mean())


def finite_or_none(name: str, value, warnings: list[str]):
    """float(value), or None (with a warning naming it) when missing or not finite."""
    if value is None:
        return None
    v = float(value)
    if not math.isfinite(v):
        warnings.append(f"{name} is {v}; written as null")
        return None
    return v


def _finite_section(out: dict, keys, warns: list[str]) -> dict:
    """The `keys` of `out` as finite floats or None; a "warnings" list if any was not."""
    res = {k: finite_or_none(k, out[k], warns) for k in keys}
    if warns:
        res["warnings"] = warns
    return res


def compute_metrics(
    final: TrajectoryGaussian,
    demos: TrajectoryGaussian,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    window_size: int,
    result,
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
    demo_positions: Tensor | None = None,
) -> dict:
    """All metrics of the module docstring as a JSON-ready dict (no NaN, plain types).

    Args:
        final: q, mean (T, D), covariance (T*D, T*D).
        demos: d, same shapes.
        sdf: signed distance, (..., D) points [units] -> (...) [units].
        safety_radius: eps [units].
        window_size: S [time steps], the resolved window length (``result.windows.T``).
        result: the `OptimizationResult` (read: initial, seconds, iterations, status,
            merge.repaired), or a loaded one (`load_result`).
        generator: randomness of the samples (q first, then d).
        n_samples: samples drawn from q and from d, >= 2.
        demo_positions: (K, T', D) the demonstrations d was fitted to [units], whose
            bounding-box diagonal is the extent of ``variance_ratio_distant`` (any T': only
            the points matter). Default None: the bounding box of the demo mean mu_d, which
            is smaller than the demos' when they spread, so more steps count as distant.
    """
    if (final.T, final.D) != (demos.T, demos.D):
        raise UserInputError(
            f"final is (T={final.T}, D={final.D}) but demos (T={demos.T}, D={demos.D}): "
            "the metrics compare a result with the demonstrations it was optimised against"
        )
    if isinstance(window_size, bool) or not isinstance(window_size, int) or window_size < 1:
        raise UserInputError(
            f"window_size={window_size!r} must be the window length in steps, an int >= 1 "
            "(a fraction like '3/15' resolves to result.windows.T)"
        )
    if not (isinstance(n_samples, int) and n_samples >= 2):
        raise UserInputError(f"n_samples={n_samples!r} must be an int >= 2")
    if not (math.isfinite(float(safety_radius)) and float(safety_radius) > 0):
        raise UserInputError(f"safety_radius={safety_radius!r} must be a distance > 0")
    if demo_positions is not None:
        shape = getattr(demo_positions, "shape", None)
        if (
            not isinstance(demo_positions, Tensor)
            or demo_positions.dim() != 3
            or shape[-1] != demos.D
            or shape[0] * shape[1] == 0
        ):
            raise UserInputError(
                f"demo_positions must be the (K, T, D={demos.D}) demonstrations (a tensor), "
                f"got {type(demo_positions).__name__} of shape {tuple(shape or ())}"
            )
        demo_positions = demo_positions.to(demos.mean)
    warns: list[str] = []
    notes: list[str] = []
    out: dict = {}
    with torch.no_grad():
        x = final.sample(n_samples, generator)  # (n, T, D)
        out["collision_free_rate"] = float(collision_free(x, sdf, 0.0).double().mean())
        out["safety_free_rate"] = float(
            collision_free(x, sdf, float(safety_radius)).double().mean()
        )
        out["kl_to_demos"] = final.kl(demos)
        out["kl_to_demos_initial"] = result.initial.kl(demos)
        out["mean_max_deviation"] = (final.mean - demos.mean).norm(dim=-1).amax()

        near = sdf(demos.mean) <= safety_radius  # (T,)
        far = far_steps(near, int(window_size))
        if bool(far.any()):
            ratio = final.variance / demos.variance  # (T, D)
            out["variance_ratio_far"] = ratio[far].mean()
        else:
            out["variance_ratio_far"] = None
            notes.append(
                f"variance_ratio_far is null: no time step is more than 2 x {window_size} "
                "steps away from the steps where the demo mean is within safety_radius"
            )
        extent = demo_extent(demos.mean if demo_positions is None else demo_positions)
        out["variance_ratio_distant"] = _ratio_distant(
            final.variance, demos.variance, sdf(demos.mean), extent, "variance_ratio_distant", notes
        )

        if final.T >= 4:
            y = demos.sample(n_samples, generator)
            out["jerk_ratio"] = mean_squared_jerk(x) / mean_squared_jerk(y)
        else:
            out["jerk_ratio"] = None
            notes.append(f"jerk_ratio is null: T={final.T} < 4 has no third difference")

    for key in METRIC_KEYS[: METRIC_KEYS.index("optimize_seconds")]:
        out[key] = finite_or_none(key, out[key], warns)
    _optimisation_entries(out, result, warns, notes)
    return {k: out[k] for k in METRIC_KEYS}


def _optimisation_entries(out: dict, result, warns: list[str], notes: list[str]) -> None:
    """The entries copied from the optimisation result, the warnings and notes, into `out`."""
    out["optimize_seconds"] = finite_or_none("optimize_seconds", result.seconds, warns)
    out["iterations"] = int(result.iterations)
    out["status"] = str(result.status)
    out["converged"] = out["status"] == "converged"
    merge = result.merge  # a MergeInfo, or its dict in a loaded result
    out["merge_repaired"] = bool(merge["repaired"] if isinstance(merge, dict) else merge.repaired)
    out["warnings"] = warns
    out["notes"] = notes


def conditioned_metrics(
    conditioned,
    reference,
    goal: Tensor,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    T: int,  # noqa: N803
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
    phase: float = 1.0,
) -> dict:
    """Metrics of one conditioned ProMP (module docstring), JSON-ready.

    Args:
        conditioned: p_g, the optimised ProMP conditioned on `goal` (a `ProMP`).
        reference: d_g, the demonstrations' ProMP conditioned on the same goal, or None
            (then ``kl_to_demos`` and ``jerk_ratio`` are null).
        goal: (D,) goal [world units].
        sdf: signed distance, (..., D) points [units] -> (...) [units].
        safety_radius: eps [units].
        T: time steps at which p_g is evaluated (phases linspace(0, 1, T)).
        generator: randomness of the samples (p_g first, then d_g).
        n_samples: samples drawn from p_g and from d_g.
        phase: phase at which the goal was observed.
        reach: what the clearance search of the goal posture found ({"reachable": bool,
            "best_clearance": m, "goal_ik_error": m}), or None (no search: null).
    """
    from torch_demoopt.promp.pipeline import trajectory_gaussian

    warns: list[str] = []
    notes: list[str] = []
    with torch.no_grad():
        p = trajectory_gaussian(conditioned, T)
        x = p.sample(n_samples, generator)  # (n, T, D)
        z = torch.tensor([float(phase)], dtype=conditioned.dtype, device=conditioned.device)
        mean_g, var_g = conditioned.marginals(z)  # (1, D) each
        g = torch.as_tensor(goal, dtype=mean_g.dtype, device=mean_g.device)
        ref = None if reference is None else trajectory_gaussian(reference, T)
        jerk = None
        if ref is not None:
            if T >= 4:
                jerk = mean_squared_jerk(x) / mean_squared_jerk(ref.sample(n_samples, generator))
            else:
                notes.append(f"jerk_ratio is null: T={T} < 4 has no third difference")
        out = {
            "collision_free_rate": collision_free(x, sdf, 0.0).double().mean(),
            "safety_free_rate": collision_free(x, sdf, float(safety_radius)).double().mean(),
            "goal_error": (mean_g[0] - g).norm(),
            "kl_to_demos": None if ref is None else p.kl(ref),
            "jerk_ratio": jerk,
            "end_std": var_g[0].sum().sqrt(),
        }
    res = _finite_section(out, CONDITIONED_KEYS, warns)
    if notes:
        res["notes"] = notes
    return res


def mean_max_step(promp, T: int) -> float:  # noqa: N803
    """Largest step ||m_{t+1} - m_t|| of a ProMP's mean at T linear phases [world units]."""
    from torch_demoopt.promp.basis import linear_phase

    z = linear_phase(T, dtype=promp.dtype, device=promp.device)
    mean, _ = promp.marginals(z)
    return float(mean.diff(dim=0).norm(dim=-1).max())


def max_step_ratio(combined, parts: Sequence, T: int) -> float | None:  # noqa: N803
    """The largest step of `combined`'s mean over the largest step of the `parts`' means,
    at T linear phases (a jump where a combination switches shows as a ratio well above 1);
    None without parts or when they do not move."""
    base = max((mean_max_step(p, T) for p in parts), default=0.0)
    return mean_max_step(combined, T) / base if base > 0 else None


def combined_metrics(
    combined,
    reference,
    goal: Tensor,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    T: int,  # noqa: N803
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
    parts: Sequence = (),
    phase: float = 1.0,
) -> dict:
    """`conditioned_metrics` of any combined primitive (a blend, a product, a sequence,
    promp/operations.py) with its goal at the end, plus ``max_step_ratio``: the largest step
    of its mean over the largest step of the `parts`' means at the same T phases (a jump
    where it switches shows as a ratio well above 1; null without parts). ``phase``: where
    the goal is observed, as in `conditioned_metrics`.
    """
    out = conditioned_metrics(
        combined, reference, goal, sdf, safety_radius, T, generator, n_samples, phase
    )
    out["max_step_ratio"] = max_step_ratio(combined, parts, T)
    return out


# ------------------------------------------------------------------------ robots


def robot_obstacle_cost(
    q: Tensor,
    spheres,
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    T: int | None = None,  # noqa: N803
) -> float:
    """Whole-arm eq.-3.2 cost, sum over steps and spheres of max(eps - d_p, 0), mean over
    samples (`obstacle_cost` with every sphere of the arm in place of the point).

    Args:
        q: (N, T, D) joint trajectories [rad] (cut at the limits), or (W, N, S, D) window
            samples of independently optimised windows.
        spheres: the arm's `RobotSpheres`.
        sdf: signed distance in the robot's base frame, (..., dim) -> (...) [world units].
        safety_radius: eps [world units].
        T: trajectory length, needed for window samples.
    """
    with torch.no_grad():
        d = robot_clearance(q, spheres, sdf)  # (..., T, P)
        c = (safety_radius - d).clamp(min=0).sum((-1, -2))  # (N,) or (W, N)
        if q.dim() == 4:
            if T is None:
                raise ValueError("robot_obstacle_cost of window samples needs T")
            W, _, S, _ = q.shape  # noqa: N806
            return float(c.mean(1).sum() * T / (W * S))
        return float(c.mean())


def _near_steps_arm(q_mean: Tensor, spheres, sdf_base, eps: float) -> Tensor:
    """(T,) True where some sphere at the configuration q_mean[t] is within eps."""
    return (robot_clearance(q_mean, spheres, sdf_base) <= eps).any(-1)


def _ratio_far(var_q: Tensor, var_d: Tensor, near: Tensor, S: int):  # noqa: N803
    far = far_steps(near, int(S))
    if not bool(far.any()):
        return None
    return (var_q / var_d)[far].mean()


def joint_metrics(
    problem,
    final: TrajectoryGaussian,
    result,
    task_demos: TrajectoryGaussian,
    window_size: int,
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
) -> dict:
    """Metrics of a joint-space optimisation (`JOINT_METRIC_KEYS`, module docstring).

    Args:
        problem: the `JointSpaceProblem` (robot, spheres, base, normalisation, limits, sdf,
            demos_task, ik, demo_dist_joint).
        final: the optimised distribution over *normalised* trajectories, mean (T, D)
            (``result.final``).
        result: the `OptimizationResult` (initial, demos, seconds, iterations, status, merge).
        task_demos: d_x, the task-space demo distribution, mean (T, dim) [world units].
        window_size: S [time steps].
        generator: randomness of the samples (q, then d, then d_x).
        n_samples: samples drawn from each distribution.
    """
    from torch_demoopt.robots.frames import end_effector_positions

    warns: list[str] = []
    notes: list[str] = []
    out: dict = {}
    base, spheres = problem.base, problem.spheres
    sdf_base = base.sdf_in_base(problem.sdf)
    eps = float(problem.obstacle_reward.safety_radius)
    lo, hi = problem.lower, problem.upper
    with torch.no_grad():
        q_dist = problem.joint_distribution(final)  # [rad]
        d_joint = problem.demo_dist_joint
        u = final.sample(n_samples, generator)  # (n, T, D) normalised
        q_raw = problem.normalization.to_joint(u)
        q = clip_to_limits(q_raw, lo, hi)
        out["collision_free_rate"] = robot_collision_free(q, spheres, sdf_base).double().mean()
        out["safety_free_rate"] = (
            robot_collision_free(q, spheres, sdf_base, margin=eps).double().mean()
        )
        out["joint_limit_rate"] = joint_limit_rate(q_raw, lo, hi)
        out["ik_max_error"] = problem.ik.max_residual
        out["kl_to_demos"] = final.kl(result.demos)
        out["kl_to_demos_initial"] = result.initial.kl(result.demos)
        out["mean_max_deviation"] = (q_dist.mean - d_joint.mean).norm(dim=-1).amax()
        q_demo_mean = clip_to_limits(d_joint.mean, lo, hi)
        near = _near_steps_arm(q_demo_mean, spheres, sdf_base, eps)
        out["variance_ratio_far"] = _ratio_far(q_dist.variance, d_joint.variance, near, window_size)
        if out["variance_ratio_far"] is None:
            notes.append(
                f"variance_ratio_far is null: no time step is more than 2 x {window_size} "
                "steps away from the steps where the arm at the demos' mean is within "
                "safety_radius"
            )
        extent = demo_extent(problem.demos_task.to(task_demos.mean))  # [world units]
        arm_clearance = robot_clearance(q_demo_mean, spheres, sdf_base).amin(-1)  # (T,)
        out["variance_ratio_distant"] = _ratio_distant(
            q_dist.variance,
            d_joint.variance,
            arm_clearance,
            extent,
            "variance_ratio_distant",
            notes,
            "the arm at the demos' mean configuration",
        )
        y = None
        if final.T >= 4:
            y = clip_to_limits(d_joint.sample(n_samples, generator), lo, hi)
            out["jerk_ratio"] = mean_squared_jerk(q) / mean_squared_jerk(y)
        else:
            out["jerk_ratio"] = None
            notes.append(f"jerk_ratio is null: T={final.T} < 4 has no third difference")

        ee = base.to_world(end_effector_positions(problem.robot, q))  # (n, T, dim)
        sdf = problem.sdf
        out["ee_collision_free_rate"] = collision_free(ee, sdf, 0.0).double().mean()
        out["ee_safety_free_rate"] = collision_free(ee, sdf, eps).double().mean()
        ee_mean = problem.to_task_space(final.mean)  # (T, dim), cut at the limits
        out["ee_mean_max_deviation"] = (ee_mean - task_demos.mean).norm(dim=-1).amax()
        near_x = sdf(task_demos.mean) <= eps
        var_ee = ee.var(0, unbiased=True)  # (T, dim)
        out["ee_variance_ratio_far"] = _ratio_far(var_ee, task_demos.variance, near_x, window_size)
        if out["ee_variance_ratio_far"] is None:
            notes.append("ee_variance_ratio_far is null: no time step is far from the obstacles")
        out["ee_variance_ratio_distant"] = _ratio_distant(
            var_ee,
            task_demos.variance,
            sdf(task_demos.mean),
            extent,
            "ee_variance_ratio_distant",
            notes,
        )
        if final.T >= 4:
            yx = task_demos.sample(n_samples, generator)
            out["ee_jerk_ratio"] = mean_squared_jerk(ee) / mean_squared_jerk(yx)
        else:
            out["ee_jerk_ratio"] = None
        out["ee_end_error"] = (ee_mean[-1] - task_demos.mean[-1]).norm()
        out["ee_start_error"] = (ee_mean[0] - task_demos.mean[0]).norm()

    for key in JOINT_METRIC_KEYS[: JOINT_METRIC_KEYS.index("optimize_seconds")]:
        out[key] = finite_or_none(key, out[key], warns)
    _optimisation_entries(out, result, warns, notes)
    return {k: out[k] for k in JOINT_METRIC_KEYS}


def joint_conditioned_metrics(
    problem,
    conditioned,
    reference,
    goal: Tensor,
    T: int,  # noqa: N803
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
    phase: float = 1.0,
    reach: dict | None = None,
    refined: bool | None = None,
) -> dict:
    """Metrics of one joint-space ProMP conditioned on a goal configuration (module
    docstring, `JOINT_CONDITIONED_KEYS`).

    Args:
        problem: the `JointSpaceProblem`.
        conditioned: p_g, the optimised joint-space ProMP conditioned on the goal (`ProMP`).
        reference: the demos' joint-space ProMP conditioned on the same, or None (then
            ``kl_to_demos`` and ``jerk_ratio`` are null).
        goal: (dim,) the task-space goal [world units].
        T: time steps at which p_g is evaluated.
        generator: randomness of the samples (p_g first, then the reference).
        n_samples: samples drawn from p_g and from the reference.
        phase: phase at which the goal was observed.
        reach: what the clearance search of the goal posture found ({"reachable": bool,
            "best_clearance": m, "goal_ik_error": m}), or None (no search: null).
        refined: whether p_g was re-optimised (`tasks.joint_promp.refine_conditioned`), or None
            (no refinement asked for).
    """
    from torch_demoopt.promp.pipeline import trajectory_gaussian
    from torch_demoopt.robots.frames import end_effector_positions

    warns: list[str] = []
    notes: list[str] = []
    base, spheres = problem.base, problem.spheres
    sdf_base = base.sdf_in_base(problem.sdf)
    eps = float(problem.obstacle_reward.safety_radius)
    lo, hi = problem.lower, problem.upper
    with torch.no_grad():
        p = trajectory_gaussian(conditioned, T)
        q_raw = p.sample(n_samples, generator)  # (n, T, D) [rad]
        q = clip_to_limits(q_raw, lo, hi)
        z = torch.tensor([0.0, float(phase)], dtype=conditioned.dtype, device=conditioned.device)
        mean_z, var_z = conditioned.marginals(z)  # (2, D) each: the start and the goal phase
        ee_z = base.to_world(end_effector_positions(problem.robot, clip_to_limits(mean_z, lo, hi)))
        ee_g, var_g = ee_z[1:], var_z[1:]
        g = torch.as_tensor(goal, dtype=ee_g.dtype, device=ee_g.device)
        start = problem.demos_task[:, 0].to(ee_z).mean(0)  # the demos' mean start
        ref = None if reference is None else trajectory_gaussian(reference, T)
        jerk = None
        if ref is not None:
            if T >= 4:
                y = clip_to_limits(ref.sample(n_samples, generator), lo, hi)
                jerk = mean_squared_jerk(q) / mean_squared_jerk(y)
            else:
                notes.append(f"jerk_ratio is null: T={T} < 4 has no third difference")
        out = {
            "collision_free_rate": robot_collision_free(q, spheres, sdf_base).double().mean(),
            "safety_free_rate": robot_collision_free(q, spheres, sdf_base, margin=eps)
            .double()
            .mean(),
            "joint_limit_rate": joint_limit_rate(q_raw, lo, hi),
            "ee_goal_error": (ee_g[0] - g).norm(),
            "ee_start_error": (ee_z[0] - start).norm(),
            "kl_to_demos": None if ref is None else p.kl(ref),
            "jerk_ratio": jerk,
            "end_std": var_g[0].sum().sqrt(),
            "best_clearance": None if reach is None else reach["best_clearance"],
            "goal_ik_error": None if reach is None else reach["goal_ik_error"],
        }
    # every entry a finite float or None, except the bool `reachable`
    flags = ("reachable", "refined")
    res = _finite_section(out, [k for k in JOINT_CONDITIONED_KEYS if k not in flags], warns)
    res["reachable"] = None if reach is None else bool(reach["reachable"])
    res["refined"] = None if refined is None else bool(refined)
    ordered = {k: res[k] for k in JOINT_CONDITIONED_KEYS}
    if warns:
        ordered["warnings"] = warns
    if notes:
        ordered["notes"] = notes
    return ordered


def task_ik_metrics(
    mapped,
    spheres,
    sdf_base: Callable[[Tensor], Tensor],
    safety_radius: float,
    tol: float,
) -> dict:
    """Robot metrics of a task-space result mapped to joints (`TASK_IK_KEYS`).

    Args:
        mapped: `tasks.joint_problem.TaskToJoint` (IK of the mean (1, T, D), of samples
            (n, T, D)).
        spheres: the arm's `RobotSpheres`.
        sdf_base: signed distance in the robot's base frame [world units].
        safety_radius: eps [world units].
        tol: IK error up to which a point counts as reached [world units].
    """
    warns: list[str] = []
    with torch.no_grad():
        qs, qm = mapped.samples.q, mapped.mean.q
        out = {
            "ik_max_error": mapped.ik_max_error,
            "ik_mean_max_error": mapped.mean.max_residual,
            "ik_reachable_rate": mapped.reachable_rate(tol),
            "arm_collision_free_rate": robot_collision_free(qs, spheres, sdf_base).double().mean(),
            "arm_safety_free_rate": robot_collision_free(qs, spheres, sdf_base, safety_radius)
            .double()
            .mean(),
            "arm_mean_collision_free": robot_collision_free(qm, spheres, sdf_base).double()[0],
        }
    return _finite_section(out, TASK_IK_KEYS, warns)
