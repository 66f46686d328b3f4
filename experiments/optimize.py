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
  rad; figures demos, dofs (rad), ee_paths, curves (+ promp_dofs, views) and ``arm.gif``.

``method=stomp`` runs the STOMP baseline on the task's problem instead
(torch_demoopt/tasks/stomp_run.py), in task space.

Errors a user can fix (bad value, missing file, impossible setting) print one line
``error: ...`` on stderr and exit with code 2, without a traceback; set
TORCH_DEMOOPT_DEBUG=1 (or pass hydra.verbose=true) to get the traceback. Typos in config
keys are caught by Hydra itself (structured configs) before the job starts.

Torch runs single-threaded unless TORCH_DEMOOPT_THREADS says otherwise: on a small shared
machine two threads are often much slower than one.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torch_demoopt.config import register_configs
from torch_demoopt.errors import UserInputError

register_configs()
log = logging.getLogger(__name__)

# numerical breakdowns (a covariance that stopped being positive definite, NaN statistics):
# reported as one line with what to try, exit code 3
NUMERICAL_ERRORS = (ArithmeticError, torch.linalg.LinAlgError)

# what counts as the user's mistake: printed as one line, exit code 2
USER_ERRORS = (UserInputError, OSError, OmegaConfBaseException)


def _threads() -> int:
    raw = os.environ.get("TORCH_DEMOOPT_THREADS", "1")
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise UserInputError(f"TORCH_DEMOOPT_THREADS={raw!r} must be a positive integer.")
    return n


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Run one job; returns the metrics. Writes the outputs listed in the module docstring."""
    import torch

    from torch_demoopt.config.schema import check_choices
    from torch_demoopt.metrics import compute_metrics, obstacle_cost
    from torch_demoopt.tasks import TASKS
    from torch_demoopt.tracking import TensorBoardLogger

    torch.set_num_threads(_threads())
    conf = OmegaConf.to_object(cfg)  # schema dataclasses: what the library takes
    config_dict = OmegaConf.to_container(cfg, resolve=True)
    check_choices(conf)
    if conf.task.name not in TASKS:
        raise UserInputError(
            f"task.name={conf.task.name!r} is unknown; choose one of {list(TASKS)}."
        )
    if conf.method == "stomp" and conf.space == "joint":
        raise UserInputError(
            "method=stomp runs in task space only; drop space=joint (or use method=reps)."
        )
    problem = TASKS[conf.task.name](conf)
    if conf.method == "stomp":
        try:
            from torch_demoopt.tasks.stomp_run import run_stomp
        except ModuleNotFoundError as e:
            if e.name != "torch_demoopt.tasks.stomp_run":
                raise
            raise UserInputError(
                "method=stomp needs torch_demoopt/tasks/stomp_run.py, which this installation "
                "does not have yet; use method=reps."
            ) from None
        return run_stomp(conf, problem, run_dir, config_dict)
    setup = None
    if conf.robot.name != "none":
        from torch_demoopt.tasks.joint import build_robot

        setup = build_robot(conf, problem.demos.D)
    if conf.space == "joint":
        return run_joint(conf, problem, setup, run_dir, config_dict)
    if getattr(problem, "goals", None) is not None and conf.promp.enabled:
        from torch_demoopt.promp.pipeline import check_goal_ids

        conf.promp.validate()  # fail before the optimisation, not after it
        check_goal_ids(conf.promp.condition_on, problem.goals.shape[0])
    sdf, eps = problem.sdf, conf.scene.safety_radius
    device = problem.demo_dist.mean.device
    T = problem.demo_dist.T  # noqa: N806

    tb = TensorBoardLogger(run_dir, conf.logger.tensorboard)
    try:
        result = _optimize_logged(
            conf,
            problem.demo_dist,
            problem.reward_fn,
            lambda samples: obstacle_cost(samples, sdf, eps, T),
            tb,
            device,
        )
        metrics = compute_metrics(
            result.final,
            result.demos,
            sdf,
            eps,
            window_size=result.windows.T,  # resolved window length S
            result=result,
            generator=torch.Generator(device=device).manual_seed(conf.seed + 1),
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

        extra = {"demonstrations": _demos_dict(problem.demos)}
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
    from torch_demoopt.viz import save_figures

    for name, fig in figs.items():
        tb.log_figure(f"figures/{name}", fig)
    save_figures(run_dir, figs)


def _write_results(run_dir: Path, tb, result, config_dict, metrics, extra, stage) -> None:
    """hparams, then result.pt and metrics.json: written last, so that a run dir holding
    these two files is a complete run."""
    from torch_demoopt.io import save_result, write_json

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


def _save_arm_gif(run_dir: Path, setup, q, problem, title: str) -> None:
    """``arm.gif``: the arm following joint trajectory q (T, D) [rad] (cut at the limits)."""
    from torch_demoopt.costs.joint_limits import clip_to_limits
    from torch_demoopt.tasks.joint import link_points
    from torch_demoopt.viz.animation import animate_arm, save_gif

    lo, hi = setup.limits
    links = link_points(setup, clip_to_limits(q.detach(), lo.to(q), hi.to(q)))  # (T, L, dim)
    anim = animate_arm(
        links, problem.scene, problem.sdf, problem.demos.positions, title=f"{setup.name}: {title}"
    )
    save_gif(anim, run_dir / "arm.gif")


def task_space_robot(conf, setup, result, sdf, metrics: dict, device):
    """Space=task with a robot: IK of the optimised mean and samples (seed Fig. 3.18); adds
    `TASK_IK_KEYS` to ``metrics`` (after the task-space keys). Returns the `TaskToJoint`."""
    import torch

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
    import torch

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
    eps = conf.scene.safety_radius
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
            prob.reward_fn,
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

        extra = {
            "demonstrations": _demos_dict(task_problem.demos),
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
    import torch

    from torch_demoopt.tasks.joint import joint_promp_stage as stage_fn

    g = torch.Generator(device=device).manual_seed(conf.seed + 3)
    stage, cond = stage_fn(conf, jt, result.final, g)
    for key, m in cond.items():
        for w in m.get("warnings", []):
            log.warning("%s: %s", key, w)
    metrics["conditioned"] = cond
    tb.log_scalars(0, {k.replace(".", "/"): v for k, v in _flat_conditioned(metrics).items()})
    log.info(
        "joint-space conditioning: %.3f ms per query; %s",
        1e3 * stage.condition_seconds,
        "; ".join(
            f"{k}: collision_free={m['collision_free_rate']}, "
            f"ee_goal_error={m['ee_goal_error']:.2g} m"
            for k, m in cond.items()
            if m["ee_goal_error"] is not None
        ),
    )
    return stage


def promp_stage(conf, problem, result, metrics: dict, tb, device):
    """ProMP of the optimised distribution, conditioned on the chosen goals; adds
    ``metrics["conditioned"]`` and logs it. Returns the `ProMPStage`."""
    import torch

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
    import torch

    from torch_demoopt.optim.optimize import optimize

    costs: list[float] = []

    def callback(iteration: int, stats: dict, samples) -> None:
        cost = cost_fn(samples)
        costs.append(cost)
        tb.log_scalars(iteration, {**stats, "cost/obstacle": cost})

    result = optimize(
        demo_dist,
        reward_fn,
        conf.optimizer,
        conf.window,
        conf.merge,
        generator=torch.Generator(device=device).manual_seed(conf.seed),
        callback=callback,
        progress=conf.logger.progress,
        project=project,
    )
    result.history["cost/obstacle"] = torch.tensor(costs, dtype=torch.float64)
    return result


def _debug() -> bool:
    if os.environ.get("TORCH_DEMOOPT_DEBUG", "") not in ("", "0"):
        return True
    try:
        return bool(HydraConfig.get().verbose)
    except ValueError:  # HydraConfig not set (called outside @hydra.main)
        return False


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = run(cfg, run_dir)
    except KeyboardInterrupt:
        if _debug():
            raise
        done = [n for n in ("result.pt", "metrics.json") if (run_dir / n).is_file()]
        what = f"{' and '.join(done)} complete" if done else "no result.pt or metrics.json written"
        print(f"error: interrupted (Ctrl-C); {what} in {run_dir}", file=sys.stderr, flush=True)
        sys.exit(130)
    except USER_ERRORS as e:
        if _debug():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        print(f"error: {msg}", file=sys.stderr, flush=True)
        sys.exit(2)
    except NUMERICAL_ERRORS as e:
        if _debug():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        print(
            f"error: numerical failure ({type(e).__name__}): {msg}. Nothing was written as a "
            "result. Try dtype=float64, a larger task.regularization.strength or a smaller "
            "optimizer.epsilon; TORCH_DEMOOPT_DEBUG=1 shows the traceback.",
            file=sys.stderr,
            flush=True,
        )
        sys.exit(3)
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
