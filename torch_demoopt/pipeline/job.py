"""`run`: one job of the toolkit, as ``experiments/optimize.py`` runs it, from a config.

Pipeline: task (demos -> d, scene, reward; torch_demoopt/tasks) -> modified REPS over
sliding windows (torch_demoopt.optimize) -> metrics -> figures. A task with goals
(pick_place: the boxes) adds the ProMP stage of seed chapter 4: ProMP of the optimised
distribution -> conditioned on the goals ``promp.condition_on`` -> their metrics
(``metrics["conditioned"]``) and figures (torch_demoopt/promp/pipeline.py). One path for
task space, task space + IK (``robot=...``), joint space (``space=joint``), the baselines
(``method=stomp | cpmp``) and warm starts (``init=<result.pt>``).

With ``run_dir`` (the CLI: the run's Hydra directory, outputs/<date>/<time>/, or
outputs/multirun/.../<num>_<overrides>/) the run writes:

    result.pt       distributions, history, config, metrics (torch_demoopt.io.load_result);
                    with goals also extra["promp"]: the ProMP state dicts (plain tensors)
    metrics.json    the keys of torch_demoopt/metrics.py (+ "conditioned" with goals)
    *.png           demos, dofs, samples, curves (+ promp_dofs, views)   (logger.figures)
    events.out.*    TensorBoard scalars/figures/hparams   (logger.tensorboard)

Every file is written atomically, and result.pt / metrics.json only after everything else
succeeded, so a run directory with a metrics.json is a complete run.

With a robot (``robot=planar_2link | kuka_iiwa14 | urdf``, torch_demoopt/tasks/robot_setup.py,
tasks/joint.py, tasks/joint_promp.py):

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

Without ``run_dir`` nothing is written: the result, metrics and figures come back in a
`RunOutput`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from torch_demoopt.errors import UserInputError

__all__ = ["RunOutput", "infeasible_hint", "run"]

log = logging.getLogger("torch_demoopt.run")


@dataclass
class RunOutput:
    """What one run gives back (`run`).

    Attributes:
        config: the schema object the run used (`torch_demoopt.config.Config`).
        metrics: the metrics (as metrics.json holds them).
        result: the `OptimizationResult` (``method=stomp``: the `StompResult`).
        figures: name -> matplotlib `Figure` (empty with ``logger.figures=false``); the
            PNG files of a run directory are these.
        problem: the task's problem (demos, d, scene, reward, distance field).
        extra: what result.pt stores besides the result (demos, warm-start record, robot,
            ProMPs).
        stage: the ProMP stage (`promp.pipeline.ProMPStage`) of a task with goals, else None.
        joint: with ``space=joint``, the `tasks.joint.JointTask` (IK'd demos, joint-space
            problem, whole-arm reward), else None.
        run_dir: where the files went, or None.
    """

    config: Any
    metrics: dict
    result: Any
    figures: dict = field(default_factory=dict)
    problem: Any = None
    extra: dict = field(default_factory=dict)
    stage: Any = None
    run_dir: Path | None = None
    joint: Any = None


def _hydra_choices() -> dict | None:
    """The config groups' choices of the Hydra job this runs in, or None outside one
    (`compose` checked them already)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return dict(HydraConfig.get().runtime.choices)
    except ValueError:
        return None


def prepare(cfg) -> tuple[Any, dict]:
    """Check a config as a run does and give (schema object, resolved plain dict).

    Args:
        cfg: a `DictConfig` (`compose`, Hydra) or a schema `Config` object.
    """
    from torch_demoopt.cli import threads
    from torch_demoopt.config.schema import check_choices, check_group_choices, check_known_keys

    if not isinstance(cfg, DictConfig):
        cfg = OmegaConf.structured(cfg)
    torch.set_num_threads(threads())
    check_known_keys(cfg)
    choices = _hydra_choices()
    if choices is not None:
        check_group_choices(choices)
    conf = OmegaConf.to_object(cfg)  # schema dataclasses: what the library takes
    config_dict = OmegaConf.to_container(cfg, resolve=True)
    check_choices(conf)
    return conf, config_dict


def _check_promp_stage(conf, problem) -> None:
    """The ProMP stage's settings against the task: goals that exist, and a goal switch
    (``promp.blend``) only where the stage runs."""
    from torch_demoopt.promp.pipeline import blend_settings, check_blend_goals, check_goal_ids

    goals = getattr(problem, "goals", None)
    if conf.promp.blend is not None and (goals is None or not conf.promp.enabled):
        why = "this task has no goals" if goals is None else "promp.enabled=false"
        raise UserInputError(
            f"promp.blend switches between boxes of the ProMP stage, which does not run here "
            f"({why}); use task=pick_place with the stage on, or drop promp.blend."
        )
    if goals is None or not conf.promp.enabled:
        return
    conf.promp.validate()
    check_goal_ids(conf.promp.condition_on, goals.shape[0])
    if conf.promp.blend is not None:
        check_blend_goals(blend_settings(conf.promp.blend, conf.promp.phase), goals.shape[0])


def run(config, run_dir: str | os.PathLike | None = None) -> RunOutput:
    """Run one job: the task's problem, the optimisation, metrics, ProMP stage, figures.

    Args:
        config: the configuration (`torch_demoopt.compose(...)`, a Hydra job's config, or a
            schema `Config` object).
        run_dir: the folder to write the run's files into (created), or None to write
            nothing.
    Returns:
        the `RunOutput` (result, metrics, figures).
    Raises:
        UserInputError: a bad value, missing file or impossible setting (named).
    """
    from torch_demoopt.metrics import compute_metrics, metric_units, obstacle_cost
    from torch_demoopt.tasks import build_problem
    from torch_demoopt.tracking import TensorBoardLogger

    conf, config_dict = prepare(config)
    if run_dir is not None:
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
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
    problem = build_problem(conf)
    if conf.method == "stomp":
        from torch_demoopt.tasks.stomp_run import run_stomp

        result, metrics, figs = run_stomp(conf, problem, run_dir, config_dict)
        return RunOutput(conf, metrics, result, figs, problem, run_dir=run_dir)
    setup = None
    if conf.robot.name != "none":
        from torch_demoopt.tasks.robot_setup import build_robot

        setup = build_robot(conf, problem.demos.D, problem=problem)
        if setup.elbow_costs is not None:
            log.info(
                "planar arm: elbow %s, by whole-arm clearance (the demos' obstacle cost on "
                "each branch: up %.3g, down %.3g)",
                setup.robot.elbow,
                setup.elbow_costs["up"],
                setup.elbow_costs["down"],
            )
    _check_promp_stage(conf, problem)  # fail before the optimisation, not after it
    if conf.space == "joint":
        return run_joint(conf, problem, setup, run_dir, config_dict)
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
        _log_findings(metrics)

        stage = None
        if getattr(problem, "goals", None) is not None and conf.promp.enabled:
            stage = promp_stage(conf, problem, result, metrics, tb, device)

        figs = {}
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
            if arm is not None and run_dir is not None:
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
        metrics["units"] = metric_units(metrics, problem.demos.units)
        _write_results(run_dir, tb, result, config_dict, metrics, extra, stage)
    finally:
        tb.close()
    return RunOutput(conf, metrics, result, figs, problem, extra, stage, run_dir)


def _log_findings(metrics: dict, where: str | None = None) -> None:
    """The metrics' warnings (a value that was not finite) as warnings, their notes (why a
    value is null by definition) as information."""
    prefix = "" if where is None else f"{where}: "
    for w in metrics.get("warnings", []):
        log.warning("%s%s", prefix, w)
    for n in metrics.get("notes", []):
        log.info("%s%s", prefix, n)


def _write_figures(run_dir: Path | None, tb, figs: dict) -> None:
    """PNG files in the run dir and the same figures in TensorBoard (nothing without a
    run dir)."""
    from torch_demoopt.viz import render_figures, save_images

    if run_dir is None:
        return
    images = render_figures(figs)  # each figure drawn once, for both
    for name, rgba in images.items():
        tb.log_image(f"figures/{name}", rgba)
    save_images(run_dir, images)


def _write_results(run_dir: Path | None, tb, result, config_dict, metrics, extra, stage) -> None:
    """The warm-start and ProMP entries, then (with a run dir) hparams, result.pt and
    metrics.json: written last, so that a run dir holding these two files is a complete
    run."""
    from torch_demoopt.io import save_result, write_json

    record = extra.get("warm_start") or {}
    if "init" in record:
        metrics["warm_start"] = {k: record[k] for k in ("init", "reoptimized")}
    if stage is not None:
        extra["promp"] = stage.state_dict()
    if run_dir is None:
        return
    tb.log_hparams(config_dict, {**metrics, **_flat_conditioned(metrics)})
    tb.flush()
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
    from torch_demoopt.tasks.robot_setup import link_points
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
        units=problem.demos.units,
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
    `tasks.joint_problem.TaskToJoint`."""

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


#: rollouts of an iteration whose whole-arm eq.-3.2 cost is logged as cost/obstacle (joint
#: space; an unbiased estimate of the mean over all of them, the rollouts being iid)
COST_SAMPLES = 200


def _first_samples(samples, n: int):
    """The first n of an iteration's samples: (N, T, D) rollouts or (W, N, S, D) window
    samples (the gaussian policy's independent windows)."""
    return samples[:, :n] if samples.dim() == 4 else samples[:n]


def run_joint(conf, task_problem, setup, run_dir: Path | None, config_dict: dict) -> RunOutput:
    """Space=joint: IK of the demos, whole-arm optimisation of the joint trajectories, joint
    metrics, figures and ``arm.gif``; writes the run directory (if any) like `run`."""

    from torch_demoopt.costs.joint_limits import clip_to_limits
    from torch_demoopt.metrics import joint_metrics, metric_units, robot_obstacle_cost
    from torch_demoopt.tasks.joint import build_joint_task
    from torch_demoopt.tracking import TensorBoardLogger

    jt = build_joint_task(conf, task_problem, setup)
    prob = jt.joint
    goals = jt.goals  # the task's, checked by `_check_promp_stage`
    eps = float(prob.obstacle_reward.safety_radius)  # robot.safety_radius or the scene's
    device = prob.demo_dist.mean.device
    T = prob.demo_dist.T  # noqa: N806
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
            # eq. 3.2's cost per iteration (a curve to watch), on the reward's own float32
            # lookup of the field and the first COST_SAMPLES of the iteration's rollouts: all
            # 1000 took 10 % of a KUKA optimisation
            lambda samples: robot_obstacle_cost(
                prob.to_joint(_first_samples(samples, COST_SAMPLES)),
                prob.spheres,
                prob.obstacle_reward.sdf,
                eps,
                T,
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
        _log_findings(metrics)

        final_q = prob.joint_distribution(result.final)
        figs = {}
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
            if run_dir is not None:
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
        metrics["units"] = metric_units(metrics, task_problem.demos.units, joint=True)
        _write_results(run_dir, tb, result, config_dict, metrics, extra, stage)
    finally:
        tb.close()
    return RunOutput(conf, metrics, result, figs, task_problem, extra, stage, run_dir, jt)


def joint_promp_stage(conf, jt, result, metrics: dict, tb, device):
    """The ProMP stage in joint space (`tasks.joint_promp.joint_promp_stage`); adds
    ``metrics["conditioned"]`` and logs it. Returns the `ProMPStage`."""

    from torch_demoopt.tasks.joint_promp import joint_promp_stage as stage_fn

    g = torch.Generator(device=device).manual_seed(conf.seed + 3)
    stage, cond = stage_fn(conf, jt, result.final, g)
    for key, m in cond.items():
        _log_findings(m, key)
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
    _record_conditioned(metrics, cond, stage, tb, "joint-space conditioning", _joint_summary)
    if stage.blend is not None:
        from torch_demoopt.tasks.joint_promp import joint_blend_metrics

        m = joint_blend_metrics(
            jt.joint, stage, result.final.T, g, conf.promp.samples, conf.promp.phase
        )
        _record_blend(metrics, m, tb, f"{stage.blend['at']:g}", jt.task.demos.units)
    return stage


def _joint_summary(key: str, m: dict) -> str | None:
    if m["ee_goal_error"] is None or m["ee_start_error"] is None:
        return None
    return (
        f"{key}: collision_free={m['collision_free_rate']}, "
        f"ee_goal_error={m['ee_goal_error']:.2g} m, ee_start_error={m['ee_start_error']:.2g} m"
    )


def _task_summary(key: str, m: dict) -> str | None:
    if m["goal_error"] is None:
        return None
    return f"{key}: collision_free={m['collision_free_rate']}, goal_error={m['goal_error']:.2g} m"


def _record_conditioned(metrics: dict, cond: dict, stage, tb, what: str, summary) -> None:
    """``metrics["conditioned"]`` = cond, its numbers to TensorBoard, one log line."""
    metrics["conditioned"] = cond
    tb.log_scalars(0, {k.replace(".", "/"): v for k, v in _flat_conditioned(metrics).items()})
    lines = [s for s in (summary(k, m) for k, m in cond.items()) if s is not None]
    log.info("%s: %.3f ms per query; %s", what, 1e3 * stage.condition_seconds, "; ".join(lines))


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
        _log_findings(cond[key], key)
    _record_conditioned(metrics, cond, stage, tb, "conditioning", _task_summary)
    if stage.blend is not None:
        m = _task_blend(conf, problem, stage, T, g)
        _record_blend(metrics, m, tb, f"{stage.blend['at']:g}", problem.demos.units)
    return stage


def _task_blend(conf, problem, stage, T: int, g) -> dict:  # noqa: N803
    """metrics.json ``blend`` of a task-space goal switch: the settings and
    `metrics.combined_metrics` of the blend against the demos' blend."""
    from torch_demoopt.metrics import combined_metrics
    from torch_demoopt.promp.pipeline import goal_key

    ((key, blended),) = stage.blended.items()
    settings = stage.blend
    parts = [stage.conditioned[goal_key(settings[k])] for k in ("from", "to")]
    m = combined_metrics(
        blended,
        stage.demos_blended[key],
        stage.goals[goal_key(settings["to"])],
        problem.sdf,
        conf.scene.safety_radius,
        T,
        g,
        conf.promp.samples,
        parts,
        conf.promp.phase,
    )
    return {**settings, **m}


def _record_blend(metrics: dict, m: dict, tb, at: str, unit: str) -> None:
    """``metrics["blend"]`` = m, its numbers to TensorBoard (``blend/...``, the settings
    left out), one log line (`unit`: the task-space unit of the goal error)."""
    _log_findings(m, "blend")
    metrics["blend"] = m
    settings = ("from", "to", "at", "width")
    tb.log_scalars(
        0,
        {f"blend/{k}": v for k, v in m.items() if isinstance(v, float) and k not in settings},
    )
    error = m.get("goal_error", m.get("ee_goal_error"))
    log.info(
        "blend box %s -> box %s at phase %s: collision_free=%s, goal_error=%s %s, "
        "max_step_ratio=%s",
        m["from"],
        m["to"],
        at,
        m["collision_free_rate"],
        None if error is None else f"{error:.2g}",
        unit,
        None if m["max_step_ratio"] is None else f"{m['max_step_ratio']:.2f}",
    )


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
