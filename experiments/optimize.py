"""Optimise a demonstration distribution around obstacles (the Hydra entry point).

    python experiments/optimize.py              # default: pick-and-place, setting D, box 4
    python experiments/optimize.py task=pick_place scene=pick_place_b promp.condition_on=[2,5]
    python experiments/optimize.py task=pick_place scene=from_point_cloud scene.path=my_scan.ply
    python experiments/optimize.py task=letter task.shape=Worm \
        'scene.obstacles=[{kind: circle, center: [-20, 5], radius: 3}]' optimizer.B=1.0
    python experiments/optimize.py -m task=letter window.size=3,11,21,41 optimizer.B=0.1,1,10
    python experiments/optimize.py task=letter scene=letter_default robot=planar_2link space=joint
    python experiments/optimize.py task=pick_place scene=pick_place_d robot=kuka_iiwa14 space=joint
    python experiments/optimize.py task=pick_place robot=urdf robot.urdf=arm.urdf robot.ee_link=tcp
    python experiments/optimize.py method=stomp task=letter
    python experiments/optimize.py method=cpmp task=letter cpmp.alpha=0.01
    tensorboard --logdir outputs/

Pipeline: task (demos -> d, scene, reward; torch_demoopt/tasks) -> modified REPS over
sliding windows (torch_demoopt.optimize) -> metrics -> outputs. A task with goals
(pick_place: the boxes) adds the ProMP stage of seed chapter 4: ProMP of the optimised
distribution -> conditioned on the goals ``promp.condition_on`` -> their metrics
(``metrics.json["conditioned"]``) and figures (torch_demoopt/promp/pipeline.py).
Written into the run's Hydra directory (outputs/<date>/<time>/, or
outputs/multirun/.../<num>_<overrides>/):

    result.pt       distributions, history, config, metrics (torch_demoopt.io.load_result);
                    with goals also extra["promp"]: the ProMP state dicts (plain tensors)
    metrics.json    the keys of torch_demoopt/metrics.py (+ "conditioned" with goals)
    *.png           demos, dofs, samples, curves (+ promp_dofs, views)   (logger.figures)
    events.out.*    TensorBoard scalars/figures/hparams   (logger.tensorboard)

Every file is written atomically, and result.pt / metrics.json only after everything else
succeeded, so a run directory with a metrics.json is a complete run.

With a robot (``robot=planar_2link | kuka_iiwa14 | urdf``, torch_demoopt/tasks/joint.py):

- ``space=task`` (default): as above, then the optimised distribution's mean and
  ``robot.ik_samples`` samples are mapped to joints by IK (seed Fig. 3.18); metrics.json
  adds the keys `TASK_IK_KEYS` (IK errors, whole-arm collision of the IK'd trajectories),
  result.pt ``extra["robot"]`` the robot and the IK'd mean, and ``arm.gif`` shows the arm
  following the IK'd mean.
- ``space=joint``: the demos are mapped to joints by IK, and the joint trajectories are
  optimised with every collision sphere of the arm in the reward, rollouts cut at the
  joint limits (seed Fig. 3.19). metrics.json holds `JOINT_METRIC_KEYS` (whole-arm
  collision, joint limits, IK error, ee_* end-effector metrics; with goals "conditioned":
  the joint-space ProMP conditioned on the IK of each goal, `JOINT_CONDITIONED_KEYS`);
  result.pt the distributions over *normalised* joint trajectories (as optimised) and in
  ``extra["robot"]`` the normalisation, the joint-space demos and the final distribution in
  rad; figures demos, dofs (rad), ee_paths, curves (+ promp_dofs, views) and ``arm.gif``
  (+ ``arm_box_<k>.gif`` per conditioned box, grasp and drop marked).

``method=stomp`` runs the STOMP baseline on the task's problem instead
(torch_demoopt/tasks/stomp_run.py), in task space.
``method=cpmp`` runs the Constrained-ProMP baseline (``cpmp.*``, baselines/cpmp.py) in
place of the optimiser, in task space: its result is wrapped as an `OptimizationResult`
(torch_demoopt/tasks/cpmp_run.py, which says what the history holds), so metrics, figures,
the ProMP stage and result.pt are those of method=reps; result.pt adds ``extra["cpmp"]``
(CPMP's weights, per-step collision probabilities, multipliers).

Errors a user can fix (bad value, missing file, impossible setting) print one line
``error: ...`` on stderr and exit with code 2, without a traceback; set
TORCH_DEMOOPT_DEBUG=1 (or pass hydra.verbose=true) to get the traceback. Typos in config
keys are caught by Hydra itself (structured configs) before the job starts, and keys
appended with ``+`` by `check_known_keys` before anything runs.

Torch runs single-threaded unless TORCH_DEMOOPT_THREADS says otherwise: on a small shared
machine two threads are often much slower than one.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torch_demoopt.cli import run_guarded, threads
from torch_demoopt.config import register_configs
from torch_demoopt.errors import UserInputError

register_configs()
log = logging.getLogger(__name__)


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Run one job; returns the metrics. Writes the outputs listed in the module docstring."""

    from torch_demoopt.config.schema import (
        check_choices,
        check_group_choices,
        check_known_keys,
    )
    from torch_demoopt.metrics import compute_metrics, obstacle_cost
    from torch_demoopt.tasks import TASKS
    from torch_demoopt.tracking import TensorBoardLogger

    torch.set_num_threads(threads())
    check_known_keys(cfg)
    check_group_choices(HydraConfig.get().runtime.choices)
    conf = OmegaConf.to_object(cfg)  # schema dataclasses: what the library takes
    config_dict = OmegaConf.to_container(cfg, resolve=True)
    check_choices(conf)
    if conf.task.name not in TASKS:
        raise UserInputError(
            f"task.name={conf.task.name!r} is unknown; choose one of {list(TASKS)}."
        )
    baseline = conf.method in ("stomp", "cpmp")
    if baseline and conf.space == "joint":
        raise UserInputError(
            f"method={conf.method} runs in task space only; drop space=joint (or use method=reps)."
        )
    if baseline and (conf.robot.name != "none" or conf.init):
        what = "one task-space trajectory" if conf.method == "stomp" else "the demos' ProMP"
        raise UserInputError(
            f"method={conf.method} optimises {what} from scratch: it takes no "
            f"robot (robot={conf.robot.name}) and no warm start (init={conf.init}); drop "
            "them, or use method=reps."
        )
    if conf.method == "cpmp":
        from torch_demoopt.baselines.cpmp import validate as validate_cpmp

        validate_cpmp(conf.cpmp)  # before the task is built
    problem = TASKS[conf.task.name](conf)
    if conf.method == "stomp":
        from torch_demoopt.tasks.stomp_run import run_stomp

        return run_stomp(conf, problem, run_dir, config_dict)
    setup = None
    if conf.robot.name != "none":
        from torch_demoopt.tasks.joint import build_robot

        setup = build_robot(conf, problem.demos.D, problem=problem)
        if setup.elbow_costs is not None:
            log.info(
                "planar arm: elbow %s, by whole-arm clearance (the demos' obstacle cost on "
                "each branch: up %.3g, down %.3g)",
                setup.robot.elbow,
                setup.elbow_costs["up"],
                setup.elbow_costs["down"],
            )
    if conf.space == "joint":
        return run_joint(conf, problem, setup, run_dir, config_dict)
    if getattr(problem, "goals", None) is not None and conf.promp.enabled:
        from torch_demoopt.promp.pipeline import check_goal_ids

        conf.promp.validate()  # fail before the optimisation, not after it
        check_goal_ids(conf.promp.condition_on, problem.goals.shape[0])
    sdf, eps = problem.sdf, conf.scene.safety_radius
    device = problem.demo_dist.mean.device
    T = problem.demo_dist.T  # noqa: N806

    def cost_fn(samples):  # eq. 3.2's cost per iteration (TensorBoard cost/obstacle)
        return obstacle_cost(samples, sdf, eps, T)

    tb = TensorBoardLogger(run_dir, conf.logger.tensorboard)
    try:
        cpmp = None
        if conf.method == "cpmp":
            result, cpmp = _cpmp_logged(conf, problem, cost_fn, tb, device)
        else:
            result = _optimize_logged(
                conf, problem.demo_dist, problem.reward_fn, cost_fn, tb, device
            )
        metrics = compute_metrics(
            result.final,
            result.demos,
            sdf,
            eps,
            window_size=result.windows.T,  # resolved window length S
            result=result,
            generator=torch.Generator(device=device).manual_seed(conf.seed + 1),
            demo_positions=problem.demos.positions,
        )
        arm = None
        if setup is not None:
            arm = task_space_robot(conf, setup, result, sdf, metrics, device)
        for w in metrics["warnings"]:
            log.warning(w)

        stage = None
        if getattr(problem, "goals", None) is not None and conf.promp.enabled:
            stage = promp_stage(conf, problem, result, metrics, tb, device)

        if conf.logger.figures:
            from torch_demoopt.viz import make_figures

            g = torch.Generator(device=device).manual_seed(conf.seed + 2)
            figs = make_figures(
                problem.demos, result, problem.scene, result.final.sample(100, g), sdf
            )
            if stage is not None:
                from torch_demoopt.viz.figures import make_promp_figures

                g = torch.Generator(device=device).manual_seed(conf.seed + 4)
                figs.update(make_promp_figures(problem.demos, stage, T, sdf, g))
            _write_figures(run_dir, tb, figs)
            if arm is not None:
                _save_arm_gif(run_dir, setup, arm.mean.q[0], problem, "arm following the IK'd mean")

        extra = {
            "demonstrations": _demos_dict(problem.demos),
            "warm_start": warm_start_record(conf, result, problem.reward_fn),
        }
        if cpmp is not None:
            extra["cpmp"] = cpmp
        if arm is not None:
            extra["robot"] = {
                **setup.state_dict(),
                "space": "task",
                "ik_mean_q": arm.mean.q[0],
                "ik_mean_residual": arm.mean.residual[0],
                "ik_samples_q": arm.samples.q,
                "ik_samples_residual": arm.samples.residual,
            }
        _write_results(run_dir, tb, result, config_dict, metrics, extra, stage)
    finally:
        tb.close()
    return metrics


def _write_figures(run_dir: Path, tb, figs: dict) -> None:
    """PNG files in the run dir and the same figures in TensorBoard."""
    from torch_demoopt.viz import render_figures, save_images

    images = render_figures(figs)  # each figure drawn once, for both
    for name, rgba in images.items():
        tb.log_image(f"figures/{name}", rgba)
    save_images(run_dir, images)


def _write_results(run_dir: Path, tb, result, config_dict, metrics, extra, stage) -> None:
    """hparams, then result.pt and metrics.json: written last, so that a run dir holding
    these two files is a complete run."""
    from torch_demoopt.io import save_result, write_json

    record = extra.get("warm_start") or {}
    if "init" in record:
        metrics["warm_start"] = {k: record[k] for k in ("init", "reoptimized")}
    tb.log_hparams(config_dict, {**metrics, **_flat_conditioned(metrics)})
    tb.flush()
    if stage is not None:
        extra["promp"] = stage.state_dict()
    save_result(run_dir / "result.pt", result, config_dict, metrics, extra)
    write_json(run_dir / "metrics.json", metrics)


def _demos_dict(demos) -> dict:
    return {
        "positions": demos.positions,
        "names": demos.names,
        "dof_names": demos.dof_names,
        "units": demos.units,
        "source": demos.source,
    }


def _save_arm_gif(
    run_dir: Path, setup, q, problem, title: str, name: str = "arm.gif", marks=None
) -> None:
    """``arm.gif`` (or `name`): the arm following joint trajectory q (T, D) [rad] (cut at
    the limits), with optional marked points ({label: (dim,) [world units]})."""
    from torch_demoopt.costs.joint_limits import clip_to_limits
    from torch_demoopt.tasks.joint import link_points
    from torch_demoopt.viz.animation import animate_arm, save_gif

    lo, hi = setup.limits
    links = link_points(setup, clip_to_limits(q.detach(), lo.to(q), hi.to(q)))  # (T, L, dim)
    anim = animate_arm(
        links,
        problem.scene,
        problem.sdf,
        problem.demos.positions,
        title=f"{setup.name}: {title}",
        marks=marks,
    )
    save_gif(anim, run_dir / name)


def _save_conditioned_gifs(run_dir: Path, setup, stage, problem, T: int) -> None:  # noqa: N803
    """``arm_box_<k>.gif``: the arm following the mean of each conditioned joint-space ProMP,
    the grasp (the demos' mean start) and the drop (the goal) marked."""
    from torch_demoopt.promp.pipeline import trajectory_gaussian

    grasp = problem.demos.positions[:, 0].mean(0)
    for key, promp in stage.conditioned.items():
        q = trajectory_gaussian(promp, T).mean  # (T, D) [rad]
        marks = {"grasp": grasp, "drop": stage.goals[key]}
        label = key.replace("_", " ")
        _save_arm_gif(
            run_dir, setup, q, problem, f"ProMP conditioned on {label}", f"arm_{key}.gif", marks
        )


def task_space_robot(conf, setup, result, sdf, metrics: dict, device):
    """Space=task with a robot: IK of the optimised mean and samples (seed Fig. 3.18); adds
    `TASK_IK_KEYS` to ``metrics`` (after the task-space keys). Returns the
    `tasks.joint_space.TaskToJoint`."""

    from torch_demoopt.tasks.joint import map_task_result

    g = torch.Generator(device=device).manual_seed(conf.seed + 5)
    mapped, robot_metrics = map_task_result(conf, setup, result.final, sdf, g)
    metrics["warnings"].extend(robot_metrics.pop("warnings", []))
    metrics.update(robot_metrics)
    log.info(
        "task space + IK: ik_max_error=%.3g, arm_collision_free_rate=%s",
        robot_metrics["ik_max_error"] or 0.0,
        robot_metrics["arm_collision_free_rate"],
    )
    return mapped


def run_joint(conf, task_problem, setup, run_dir: Path, config_dict: dict) -> dict:
    """Space=joint: IK of the demos, whole-arm optimisation of the joint trajectories, joint
    metrics, figures and ``arm.gif``; writes the run directory like `run`."""

    from torch_demoopt.costs.joint_limits import clip_to_limits
    from torch_demoopt.metrics import joint_metrics, robot_obstacle_cost
    from torch_demoopt.tasks.joint import build_joint_task
    from torch_demoopt.tracking import TensorBoardLogger

    jt = build_joint_task(conf, task_problem, setup)
    prob = jt.joint
    goals = jt.goals
    if goals is not None and conf.promp.enabled:
        from torch_demoopt.promp.pipeline import check_goal_ids

        conf.promp.validate()
        check_goal_ids(conf.promp.condition_on, goals.shape[0])
    eps = float(prob.obstacle_reward.safety_radius)  # robot.safety_radius or the scene's
    device = prob.demo_dist.mean.device
    T = prob.demo_dist.T  # noqa: N806
    sdf_base = prob.base.sdf_in_base(task_problem.sdf)
    log.info(
        "joint space: %s, %d joints, %d collision spheres, IK of the demos: max error %.3g",
        setup.name,
        prob.D,
        len(prob.spheres),
        prob.ik.max_residual,
    )

    tb = TensorBoardLogger(run_dir, conf.logger.tensorboard)
    try:
        result = _optimize_logged(
            conf,
            prob.demo_dist,
            jt.reward_fn,  # whole-arm reward, plus the end-effector goal term (robot.goal_*)
            lambda samples: robot_obstacle_cost(
                prob.to_joint(samples), prob.spheres, sdf_base, eps, T
            ),
            tb,
            device,
            project=prob.project,
        )
        metrics = joint_metrics(
            prob,
            result.final,
            result,
            task_problem.demo_dist,
            window_size=result.windows.T,
            generator=torch.Generator(device=device).manual_seed(conf.seed + 1),
        )
        stage = None
        if goals is not None and conf.promp.enabled:
            stage = joint_promp_stage(conf, jt, result, metrics, tb, device)
        for w in metrics["warnings"]:
            log.warning(w)

        final_q = prob.joint_distribution(result.final)
        if conf.logger.figures:
            from torch_demoopt.viz.figures import make_joint_figures, make_joint_promp_figures

            g = torch.Generator(device=device).manual_seed(conf.seed + 2)
            figs = make_joint_figures(
                task_problem.demos, result, prob, task_problem, result.final.sample(100, g), goals
            )
            if stage is not None:
                g = torch.Generator(device=device).manual_seed(conf.seed + 4)
                figs.update(make_joint_promp_figures(task_problem.demos, stage, prob, T, g))
            _write_figures(run_dir, tb, figs)
            _save_arm_gif(
                run_dir, setup, final_q.mean, task_problem, "optimised mean (joint space)"
            )
            if stage is not None:
                _save_conditioned_gifs(run_dir, setup, stage, task_problem, T)

        extra = {
            "demonstrations": _demos_dict(task_problem.demos),
            "warm_start": warm_start_record(conf, result, jt.reward_fn, prob.project),
            "robot": {
                **setup.state_dict(),
                "space": "joint",
                "normalization": {
                    "scale": prob.normalization.scale,
                    "offset": prob.normalization.offset,
                },
                "demos_joint": prob.demos_joint,
                "ik_residual": prob.ik.residual,
                "final_joint": {"mean": final_q.mean, "covariance": final_q.covariance},
                "demos_joint_dist": {
                    "mean": prob.demo_dist_joint.mean,
                    "covariance": prob.demo_dist_joint.covariance,
                },
                "mean_ee_path": prob.to_task_space(result.final.mean),
                "mean_q_cut": clip_to_limits(final_q.mean, prob.lower, prob.upper),
            },
        }
        _write_results(run_dir, tb, result, config_dict, metrics, extra, stage)
    finally:
        tb.close()
    return metrics


def joint_promp_stage(conf, jt, result, metrics: dict, tb, device):
    """The ProMP stage in joint space (`tasks.joint.joint_promp_stage`); adds
    ``metrics["conditioned"]`` and logs it. Returns the `ProMPStage`."""

    from torch_demoopt.tasks.joint import joint_promp_stage as stage_fn

    g = torch.Generator(device=device).manual_seed(conf.seed + 3)
    stage, cond = stage_fn(conf, jt, result.final, g)
    for key, m in cond.items():
        for w in m.get("warnings", []):
            log.warning("%s: %s", key, w)
        if m.get("reachable") is False:
            log.warning(
                "%s is out of reach: no arm posture within robot.max_ik_residual of it keeps "
                "every sphere clear of the obstacles (best clearance %.3f m); its conditioned "
                "ProMP is kept, whole-arm collision-free %s (metrics.json "
                "conditioned.%s.reachable = false).",
                key,
                m["best_clearance"],
                m["collision_free_rate"],
                key,
            )
    metrics["conditioned"] = cond
    tb.log_scalars(0, {k.replace(".", "/"): v for k, v in _flat_conditioned(metrics).items()})
    log.info(
        "joint-space conditioning: %.3f ms per query; %s",
        1e3 * stage.condition_seconds,
        "; ".join(
            f"{k}: collision_free={m['collision_free_rate']}, "
            f"ee_goal_error={m['ee_goal_error']:.2g} m, ee_start_error={m['ee_start_error']:.2g} m"
            for k, m in cond.items()
            if m["ee_goal_error"] is not None and m["ee_start_error"] is not None
        ),
    )
    return stage


def promp_stage(conf, problem, result, metrics: dict, tb, device):
    """ProMP of the optimised distribution, conditioned on the chosen goals; adds
    ``metrics["conditioned"]`` and logs it. Returns the `ProMPStage`."""

    from torch_demoopt.metrics import conditioned_metrics
    from torch_demoopt.promp.pipeline import run_promp_stage

    stage = run_promp_stage(result.final, result.demos, problem.goals, conf.promp)
    g = torch.Generator(device=device).manual_seed(conf.seed + 3)
    T = result.final.T  # noqa: N806
    cond = {}
    for key, promp in stage.conditioned.items():
        cond[key] = conditioned_metrics(
            promp,
            stage.demos_conditioned[key],
            stage.goals[key],
            problem.sdf,
            conf.scene.safety_radius,
            T,
            g,
            conf.promp.samples,
            conf.promp.phase,
        )
        for w in cond[key].get("warnings", []):
            log.warning("%s: %s", key, w)
    metrics["conditioned"] = cond
    tb.log_scalars(0, {k.replace(".", "/"): v for k, v in _flat_conditioned(metrics).items()})
    log.info(
        "conditioning: %.3f ms per query; %s",
        1e3 * stage.condition_seconds,
        "; ".join(
            f"{k}: collision_free={m['collision_free_rate']}, goal_error={m['goal_error']:.2g} m"
            for k, m in cond.items()
            if m["goal_error"] is not None
        ),
    )
    return stage


def _flat_conditioned(metrics: dict) -> dict:
    """``{"conditioned.box_4.goal_error": 0.001, ...}``: the numeric conditioned metrics."""
    out = {}
    for key, m in metrics.get("conditioned", {}).items():
        for name, v in m.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                out[f"conditioned.{key}.{name}"] = v
    return out


def _optimize_logged(conf, demo_dist, reward_fn, cost_fn, tb, device, project=None):
    """`optimize` with the run's settings; logs every iteration (and the eq.-3.2 cost of the
    iteration's samples, `cost_fn(samples) -> float`) to TensorBoard and keeps that cost in
    the result's history as "cost/obstacle"."""

    from torch_demoopt.optim.optimize import optimize

    callback, costs = _logging_callback(cost_fn, tb)
    generator = torch.Generator(device=device).manual_seed(conf.seed)
    if conf.init:
        result = _warm_started(conf, demo_dist, reward_fn, generator, callback, project)
    else:
        result = optimize(
            demo_dist,
            reward_fn,
            conf.optimizer,
            conf.window,
            conf.merge,
            generator=generator,
            callback=callback,
            progress=conf.logger.progress,
            project=project,
        )
    result.history["cost/obstacle"] = torch.tensor(costs, dtype=torch.float64)
    if result.status == "infeasible":
        log.warning(infeasible_hint(conf))
    return result


def infeasible_hint(conf) -> str:
    """The one line printed when no rollout cleared the scene lately (status infeasible)."""
    return (
        f"status infeasible: not one rollout of the last {conf.optimizer.patience} iterations "
        "was free of the obstacles, so the result is the best distribution found; if a way "
        f"around exists, give the optimiser more room: a smaller optimizer.B (now "
        f"{conf.optimizer.B}), more optimizer.iterations (now {conf.optimizer.iterations}) or "
        f"a larger window.size (now {conf.window.size})"
    )


def _logging_callback(cost_fn, tb):
    """The per-iteration callback of the optimisers, and the list of costs it fills."""
    costs: list[float] = []

    def callback(iteration: int, stats: dict, samples) -> None:
        cost = cost_fn(samples)
        costs.append(cost)
        tb.log_scalars(iteration, {**stats, "cost/obstacle": cost})

    return callback, costs


def _cpmp_logged(conf, problem, cost_fn, tb, device):
    """method=cpmp in place of `_optimize_logged` (tasks/cpmp_run.py): CPMP on the task's
    demos and distance field with ``conf.cpmp`` and r = scene.safety_radius, every outer
    iteration logged like an optimiser iteration (with "cost/obstacle" of its monitoring
    samples). Returns the `OptimizationResult` and `cpmp_record` (result.pt extra)."""

    from torch_demoopt.tasks.cpmp_run import cpmp_optimization, cpmp_record

    callback, costs = _logging_callback(cost_fn, tb)
    eps = float(conf.scene.safety_radius)
    result, res = cpmp_optimization(
        problem.demos.positions,
        problem.demo_dist,
        problem.reward_fn,
        problem.sdf,
        eps,
        conf.cpmp,
        conf.window,
        generator=torch.Generator(device=device).manual_seed(conf.seed),
        callback=callback,
        progress=conf.logger.progress,
    )
    result.history["cost/obstacle"] = torch.tensor(costs, dtype=torch.float64)
    log.info(
        "CPMP: %s after %d outer iterations, KL(q_w || d_w)=%.3g nats, "
        "max collision probability %.3g (alpha=%g), max violation %.3g",
        res.status,
        res.iterations,
        res.kl,
        float(res.probabilities.max()),
        conf.cpmp.alpha,
        res.max_violation,
    )
    return result, cpmp_record(res, eps)


def _warm_started(conf, demo_dist, reward_fn, generator, callback, project):
    """`init=<result.pt>`: continue from a previous run (optim/warm_start.py)."""
    import dataclasses

    from torch_demoopt.io import load_result
    from torch_demoopt.optim.optimize import validate
    from torch_demoopt.optim.warm_start import warm_start

    path = Path(os.path.expanduser(conf.init))
    prev = load_result(path)
    T, D = demo_dist.T, demo_dist.D  # noqa: N806
    if (prev.final.T, prev.final.D) != (T, D):
        raise UserInputError(
            f"init={path}: that run has T={prev.final.T} steps of D={prev.final.D} DoF, this one "
            f"T={T}, D={D}; warm-start from a run of the same task (and space)."
        )
    windows = validate(conf.optimizer, conf.window, conf.merge, T, D)
    same = torch.equal(prev.window_starts.cpu(), windows.starts.cpu())
    if not same or prev.windows.T != windows.size:
        raise UserInputError(
            f"init={path}: that run used windows of {prev.windows.T} steps starting at "
            f"{prev.window_starts.tolist()}, this one {windows.size} steps starting at "
            f"{windows.starts.tolist()}; set window.size/window.stride as in that run."
        )
    stored = prev.extra.get("warm_start") or {}
    warm = conf.warm_start
    before = stored.get("window_rewards")
    demos_prev = prev.demos.to(dtype=demo_dist.mean.dtype, device=demo_dist.mean.device)
    # the same demos fitted in float32 differ from a float64 fit by ~1e-4 relative
    both64 = prev.demos.mean.dtype == demo_dist.mean.dtype == torch.float64
    rtol = 1e-5 if both64 else 1e-3
    same_demos = all(
        torch.allclose(a, b, rtol=rtol, atol=rtol * float(b.abs().max()))
        for a, b in [
            (demos_prev.mean, demo_dist.mean),
            (demos_prev.covariance, demo_dist.covariance),
        ]
    )
    if before is None or not same_demos:
        log.warning(
            "init=%s: %s; every window is re-optimised",
            path,
            "its demonstrations differ from this run's"
            if not same_demos
            else "it stores no window rewards (written by an older version)",
        )
        before = None
    else:  # the stored rewards were averaged over these samples: compare on the same ones
        warm = dataclasses.replace(warm, samples=int(stored["samples"]), seed=int(stored["seed"]))
    dtype, device = demo_dist.mean.dtype, demo_dist.mean.device
    return warm_start(
        prev.final.to(dtype=dtype, device=device),
        demo_dist,
        reward_fn,
        before=before,
        eta=None if prev.eta is None else prev.eta.to(dtype=dtype, device=device),
        config=conf.optimizer,
        window=conf.window,
        merge=conf.merge,
        warm=warm,
        generator=generator,
        project=project,
        callback=callback,
    )


def warm_start_record(conf, result, reward_fn, project=None) -> dict:
    """What a later ``init=`` of this run compares against (result.pt ``extra.warm_start``):
    the expected window rewards of the result under this run's reward."""
    from torch_demoopt.optim.warm_start import window_rewards
    from torch_demoopt.optim.windows import Windows

    windows = Windows.build(result.final.T, conf.window.size, conf.window.stride)
    warm = conf.warm_start
    rewards = window_rewards(result.final, reward_fn, windows, warm.samples, warm.seed, project)
    record = {"window_rewards": rewards, "samples": warm.samples, "seed": warm.seed}
    if conf.init:
        record["init"] = str(conf.init)
        reopt = result.reoptimized
        record["reoptimized"] = windows.W if reopt is None else int(reopt.sum())
    return record


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = run_guarded(lambda: run(cfg, run_dir), run_dir, ("result.pt", "metrics.json"))
    if metrics is None:  # failed inside a sweep: recorded in its folder, the sweep goes on
        return
    keys = (
        "collision_free_rate",
        "safety_free_rate",
        "kl_to_demos",
        "variance_ratio_far",
        "status",
        "optimize_seconds",
    )
    log.info("%s -> %s", ", ".join(f"{k}={metrics.get(k)}" for k in keys), run_dir)


if __name__ == "__main__":
    main()
