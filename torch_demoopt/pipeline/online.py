"""`run_online`: online re-optimisation while an obstacle moves (experiments/online.py).

The pick-and-place task of seed 4.3 (task space, window 3/15). The distribution is first
optimised offline for the scene at t = 0 (the seed's offline step); then, at every update
of the simulated clock (``online.rate`` per second for ``online.duration`` seconds), the
sphere ``online.obstacle`` moves along its path from ``online.path_start`` to
``online.path_end`` and `OnlineOptimizer.update` (torch_demoopt/tasks/online.py)
warm-starts the optimisation, re-optimising only the windows the move reaches, within
``online.budget`` seconds of wall time including the ProMP and its collision check.

``online.scene_source=point_cloud`` runs the seed's sensor path instead of the exact
distance: every update the synthetic depth camera scans the scene (the static background
cast once and remembered, `scene.sdf_update.BackgroundScanner`; the scan is the sensor's
time, reported as ``scan_seconds``), and the grid distance field is brought up to date
only where the cloud changed (`IncrementalPointCloudSDF`, truncated at
``online.truncation``; this counts against the budget, ``sdf_seconds``). The collision
checks then read the grid field too.

Written into the run's Hydra directory (outputs/online/<date>/<time>/):

    online.json     one row per update: time, obstacle centre, wall time, iterations,
                    re-optimised windows, collision-free rate of the served ProMP (and of it
                    conditioned on each goal of promp.condition_on), KL to the demos
    online.pt       the served distributions (weights_only-safe tensors): times (S,),
                    centers (S, 3), means (S, T, 3), covariances (S, T*3, T*3)
    online.png      wall time, collision-free rate and deviation over time (logger.figures)
    online.gif      the served ProMP and the obstacle at every update (logger.figures)
    events.out.*    TensorBoard: online/* scalars per update (logger.tensorboard)
    metrics.json    the summary: budget met, steps below collision-free 0.99 (listed, with
                    their times), wall-time statistics; written last

Errors are reported as by experiments/optimize.py (one line, exit code 2 or 3).
"""

from __future__ import annotations

import logging
import os
import statistics
from dataclasses import dataclass, field
from pathlib import Path

import torch

from torch_demoopt.errors import UserInputError

__all__ = ["BAR", "OnlineOutput", "run_online", "summarize"]

log = logging.getLogger("torch_demoopt.online")

BAR = 0.99  # the collision-free rate an update must reach (issue 7)


@dataclass
class OnlineOutput:
    """What `run_online` gives back.

    Attributes:
        metrics: the summary (metrics.json).
        rows: one dict per update (online.json).
        served: the served distributions: times (S,), centers (S, 3), means (S, T, 3),
            covariances (S, T*3, T*3) (online.pt).
        figures: name -> matplotlib `Figure` (``online``), empty with logger.figures=false.
    """

    metrics: dict
    rows: list
    served: dict
    figures: dict = field(default_factory=dict)


def run_online(config, run_dir: str | os.PathLike | None = None) -> OnlineOutput:
    """Run the moving-obstacle demo (module docstring).

    Args:
        config: ``compose(..., config_name="online")``, a Hydra job's config or a schema
            `Config` object.
        run_dir: the folder for online.json, online.pt, figures, metrics.json; None writes
            nothing.
    """
    from torch_demoopt.io import atomic_path, write_json
    from torch_demoopt.pipeline.job import prepare
    from torch_demoopt.promp.pipeline import check_goal_ids, trajectory_gaussian
    from torch_demoopt.tasks import build_problem
    from torch_demoopt.tasks.online import OnlineOptimizer, moving_obstacle_scenes
    from torch_demoopt.tracking import TensorBoardLogger

    conf, config_dict = prepare(config)
    if run_dir is not None:
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
    if conf.task.name != "pick_place" or conf.space != "task" or conf.method != "reps":
        raise UserInputError(
            "experiments/online.py runs the pick-and-place task in task space with this "
            f"method: got task={conf.task.name}, space={conf.space}, method={conf.method}."
        )
    if conf.init or conf.robot.name != "none":
        raise UserInputError(
            "experiments/online.py starts from the demonstrations and warm-starts itself "
            f"at every update, in task space: it takes no init (init={conf.init}) and no "
            f"robot (robot={conf.robot.name}); drop them."
        )
    if conf.scene.source != "primitives":
        raise UserInputError(
            f"scene.source={conf.scene.source}: the online demo moves a primitive through a "
            "scene of primitives; for the sensor path use online.scene_source=point_cloud "
            "(a synthetic depth camera scans that scene)."
        )
    conf.online.validate()
    conf.promp.validate()
    problem = build_problem(conf)
    goal_ids = check_goal_ids(conf.promp.condition_on, problem.goals.shape[0])
    eps, weight = conf.scene.safety_radius, conf.scene.obstacle_weight
    static = [dict(o) for o in conf.scene.obstacles]
    times, scenes = moving_obstacle_scenes(static, conf.online, eps)
    device = problem.demo_dist.mean.device
    gen = torch.Generator(device=device).manual_seed(conf.seed)
    fig_gen = torch.Generator(device=device).manual_seed(conf.seed + 2)
    loop = OnlineOptimizer(
        problem.demo_dist,
        eps,
        weight,
        conf.online,
        conf.optimizer,
        conf.window,
        conf.merge,
        conf.promp,
        conf.warm_start,
        goals={k: problem.goals[k - 1] for k in goal_ids},
        generator=gen,
    )

    fields = _fields(conf, problem, scenes, static)
    first = loop.initialize(fields(scenes[0])[0])
    log.info(
        "offline start for t=0: %s after %d iterations, %.2f s",
        first.status,
        first.iterations,
        first.seconds,
    )
    radius = float(conf.online.obstacle.get("radius", 0.0))
    rows, frames, means, covs, centers = [], [], [], [], []
    T = problem.demo_dist.T  # noqa: N806
    tb = TensorBoardLogger(run_dir, conf.logger.tensorboard)
    try:
        for step, (t, scene) in enumerate(zip(times.tolist()[1:], scenes[1:], strict=True), 1):
            sdf, spent, scan = fields(scene)
            up = loop.update(sdf, spent)
            center = scene.obstacles[-1].center
            row = {"step": step, "time": t, "center": list(center), **up.summary()}
            row.update(sdf_seconds=spent, scan_seconds=scan)
            rows.append(row)
            tb.log_scalars(
                step,
                {
                    "online/seconds": up.seconds,
                    "online/iterations": up.iterations,
                    "online/reoptimized_windows": up.reoptimized,
                    "online/collision_free": up.collision_free,
                    "kl/demos": up.kl_to_demos,
                },
            )
            means.append(up.distribution.mean)
            covs.append(up.distribution.covariance)
            centers.append(torch.tensor(center, dtype=torch.float64))
            if conf.logger.figures and run_dir is not None:  # the frames of online.gif
                served_promp = trajectory_gaussian(up.promp, T)
                frames.append(
                    {
                        "center": torch.tensor(center),
                        "radius": radius,
                        "mean": served_promp.mean,
                        "samples": served_promp.sample(20, fig_gen),
                        "title": f"t = {t:.1f} s: {1e3 * up.seconds:.0f} ms, "
                        f"{up.reoptimized}/{up.windows} windows, "
                        f"collision-free {up.collision_free:.3f}",
                    }
                )
            if not up.within_budget or up.collision_free < BAR:
                log.warning(
                    "t=%.1f s: %.0f ms, collision-free %.3f", t, 1e3 * up.seconds, up.collision_free
                )
        metrics = summarize(rows, conf, first)
        served = {
            "times": times[1:].clone(),
            "centers": torch.stack(centers),
            "means": torch.stack(means).cpu(),
            "covariances": torch.stack(covs).cpu(),
        }
        figs = {}
        if conf.logger.figures:
            from torch_demoopt.viz.online import plot_online

            figs = {"online": plot_online(rows, conf.online.budget, BAR)}
        out = OnlineOutput(metrics, rows, served, figs)
        if run_dir is None:
            return out
        with atomic_path(run_dir / "online.pt") as tmp:
            torch.save(served, tmp)
        write_json(run_dir / "online.json", rows)
        if figs:
            from torch_demoopt.viz import render_figures, save_images
            from torch_demoopt.viz.animation import save_gif
            from torch_demoopt.viz.online import animate_online

            images = render_figures(figs)
            tb.log_image("figures/online", images["online"])
            save_images(run_dir, images)
            anim = animate_online(frames, problem.demos.positions, static, eps)
            save_gif(anim, run_dir / "online.gif", fps=conf.online.rate)
        tb.log_hparams(config_dict, _scalars(metrics))
        tb.flush()
        write_json(run_dir / "metrics.json", metrics)
    finally:
        tb.close()
    return out


def _fields(conf, problem, scenes, static):
    """scene -> (distance field callable, seconds spent on it, seconds of the scan)."""
    import time

    dtype = problem.demo_dist.mean.dtype
    if conf.online.scene_source == "primitives":

        def exact(scene):
            return (lambda p: scene.analytic_sdf(p.to(dtype))), 0.0, 0.0

        return exact
    from torch_demoopt.scene import Scene
    from torch_demoopt.scene.sdf_update import BackgroundScanner, IncrementalPointCloudSDF
    from torch_demoopt.tasks.pick_place import grid_bounds

    fixed = Scene.from_config(static, 3, conf.scene.safety_radius).obstacles
    scanner = BackgroundScanner(fixed)
    lo, hi = grid_bounds(conf.scene, problem.demos.positions, scenes[0])
    resolution = conf.scene.grid_resolution or 128
    field = IncrementalPointCloudSDF(
        scanner.scan(scenes[0].obstacles[len(fixed) :]),
        lo,
        hi,
        resolution,
        fill=conf.scene.fill,
        truncation=conf.online.truncation,
        dtype=dtype,
        device=problem.demo_dist.mean.device,  # the field where the rollouts are
    )
    field.check_safety_radius(conf.scene.safety_radius)

    def sensed(scene):
        t0 = time.perf_counter()
        cloud = scanner.scan(scene.obstacles[len(fixed) :])
        t1 = time.perf_counter()
        up = field.update(cloud)
        return up.sdf, time.perf_counter() - t1, t1 - t0

    return sensed


def summarize(rows: list[dict], conf, first) -> dict:
    """The demo's summary: budget and collision-free bar, failing steps listed."""
    seconds = [r["seconds"] for r in rows]
    below = [
        {"step": r["step"], "time": r["time"], "collision_free_rate": r["collision_free_rate"]}
        for r in rows
        if r["collision_free_rate"] < BAR
    ]
    over = [
        {"step": r["step"], "time": r["time"], "seconds": r["seconds"]}
        for r in rows
        if not r["within_budget"]
    ]
    n = len(rows)
    ordered = sorted(seconds)
    return {
        "scenario": conf.online.scenario,
        "scene_source": conf.online.scene_source,
        "sdf_seconds_max": max(r["sdf_seconds"] for r in rows),
        "updates": n,
        "budget_seconds": conf.online.budget,
        "seconds_max": max(seconds),
        "seconds_median": statistics.median(seconds),
        "seconds_p95": ordered[min(n - 1, int(0.95 * n))],
        "within_budget_fraction": 1.0 - len(over) / n,
        "over_budget_steps": over,
        "collision_free_bar": BAR,
        "collision_free_fraction": 1.0 - len(below) / n,
        "below_bar_steps": below,
        "collision_free_rate_min": min(r["collision_free_rate"] for r in rows),
        "iterations_mean": statistics.mean(r["iterations"] for r in rows),
        "reoptimized_windows_mean": statistics.mean(r["reoptimized_windows"] for r in rows),
        "windows": rows[0]["windows"],
        "kl_to_demos_max": max(r["kl_to_demos"] for r in rows),
        "max_deviation_max": max(r["max_deviation"] for r in rows),
        "offline_start": {
            "status": first.status,
            "iterations": first.iterations,
            "seconds": first.seconds,
        },
    }


def _scalars(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and k != "updates"}
