"""One STOMP job of the experiment entry point (``experiments/optimize.py method=stomp``).

The baseline the seed compares against (sections 3.2.1 and 3.3.1, Figs. 3.9 and 3.15):
`torch_demoopt.baselines.stomp` run on the same problem as our method (the task's
demonstration distribution d, its per-step obstacle reward of eq. 3.2 and its distance
field), with the ``stomp.*`` config (`StompConfig`) and ``seed``. STOMP returns one
trajectory, not a distribution, so it gets its own metrics (below) and result file.

Written into the run directory, every file atomically (torch_demoopt.io), ``result.pt`` and
``metrics.json`` last so that a folder with a metrics.json is a complete run:

    result.pt       torch.save of plain containers and CPU tensors (loads with
                    ``torch.load(path, weights_only=True)``, or `load_stomp_result`):
                    {"format": "torch_demoopt.stomp_result", "version": 1, "method": "stomp",
                     "trajectory": (T, D), "initial": (T, D),
                     "demos": {"mean": (T, D), "covariance": (T*D, T*D)},  # time-major
                     "history": {tag: (iterations,) float64},
                     "status", "iterations", "seconds",
                     "config": the run's config, "stomp": the StompConfig as a dict,
                     "metrics": as metrics.json, "extra": {"demonstrations": {...}}}
    metrics.json    the keys of `STOMP_METRIC_KEYS` (below)
    trajectory.png  demos, obstacles, STOMP's start and result          (logger.figures)
    curves.png      cost/total, cost/obstacle, cost/smoothness per iteration
    events.out.*    TensorBoard: every STOMP history tag per iteration (cost/total,
                    cost/obstacle, cost/smoothness, cost/rollouts, noise/std), the figures,
                    hparams with the metrics                              (logger.tensorboard)

Metrics (x = STOMP's trajectory (T, D), d = the demonstration distribution):

- ``collision_free_rate``: 1.0 if every step of x has SDF > 0, else 0.0 (one run is one
  trajectory; averaged over seeds it is the rate of collision-free runs);
  ``safety_free_rate``: the same with SDF > scene.safety_radius.
- ``demo_log_likelihood``: log d(x) [nats].
- ``mean_max_deviation``: max_t ||x(t) - mu_d(t)|| [demo units] (the name of the key of our
  method's metrics.json, where it is measured on the mean of the final distribution).
- ``jerk``: mean squared third difference of x [units^2 / step^6]; ``jerk_ratio``: jerk
  over the same of 1000 samples of d (generator ``seed + 1``, as our method's jerk_ratio).
  Both null for T < 4.
- ``kl_to_demos``, ``variance_ratio_far``: always null, STOMP has no distribution; kept so
  that sweeps mixing both methods have the same columns.
- ``optimize_seconds``, ``iterations``, ``converged``, ``status``: from `StompResult`.
- ``method``: "stomp". ``warnings``: values written as null because they were not finite.

TensorBoard's ``cost/obstacle`` here is STOMP's own state cost, sum_t -reward (the reward
of costs/obstacle.py: weight x penetration / eps per step), not the unscaled eq.-3.2 cost
that our method logs under the same tag; ``cost/total`` adds the smoothness cost
1/2 w ||A theta + b||^2 (baselines/stomp.py).
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Mapping
from pathlib import Path

import torch

from torch_demoopt.baselines.stomp import StompConfig, StompResult, stomp
from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.errors import UserInputError
from torch_demoopt.io import atomic_path, to_plain, write_json
from torch_demoopt.metrics import finite_or_none, mean_squared_jerk, metric_units

__all__ = [
    "STOMP_FORMAT",
    "STOMP_METRIC_KEYS",
    "STOMP_VERSION",
    "load_stomp_result",
    "plot_stomp_curves",
    "plot_stomp_trajectory",
    "run_stomp",
    "stomp_config",
    "stomp_metrics",
]

log = logging.getLogger(__name__)

STOMP_FORMAT = "torch_demoopt.stomp_result"
STOMP_VERSION = 1
STOMP_METRIC_KEYS = (
    "method",
    "collision_free_rate",
    "safety_free_rate",
    "demo_log_likelihood",
    "mean_max_deviation",
    "jerk",
    "jerk_ratio",
    "kl_to_demos",
    "variance_ratio_far",
    "optimize_seconds",
    "iterations",
    "converged",
    "status",
    "warnings",
)
_CURVE_TAGS = ("cost/total", "cost/obstacle", "cost/smoothness")


def stomp_config(value) -> StompConfig:
    """``conf.stomp`` as a `StompConfig`: the dataclass itself, a mapping of its fields or
    None (the defaults)."""
    if value is None:
        return StompConfig()
    if isinstance(value, StompConfig):
        return value
    if isinstance(value, Mapping):
        names = {f.name for f in dataclasses.fields(StompConfig)}
        unknown = sorted(str(k) for k in value if k not in names)
        if unknown:
            raise UserInputError(
                f"stomp config has unknown key(s) {unknown}; known are {sorted(names)}."
            )
        return StompConfig(**dict(value))
    raise UserInputError(
        f"stomp config must be a StompConfig or a mapping of its fields, got "
        f"{type(value).__name__}."
    )


def stomp_metrics(
    result: StompResult,
    demos,
    sdf,
    safety_radius: float,
    generator: torch.Generator | None = None,
    n_samples: int = 1000,
) -> dict:
    """The metrics of the module docstring as a JSON-ready dict (no NaN, plain types).

    Args:
        result: `StompResult`, trajectory (T, D) [demo units].
        demos: d, a `TrajectoryGaussian` with mean (T, D), covariance (T*D, T*D).
        sdf: signed distance, (..., D) points [demo units] -> (...) [demo units].
        safety_radius: eps [demo units], the clearance of ``safety_free_rate``.
        generator: randomness of the n_samples samples of d (jerk_ratio).
        n_samples: samples of d for the jerk reference.
    """
    x = result.trajectory.detach()
    if x.shape != demos.mean.shape:
        raise UserInputError(
            f"STOMP trajectory of shape {tuple(x.shape)} does not match the demos' mean "
            f"{tuple(demos.mean.shape)}"
        )
    warns: list[str] = []
    with torch.no_grad():
        base = result.metrics(demos, sdf, 0.0)  # demo_log_likelihood, max_deviation, jerk, ...
        safe = float(collision_free(x[None], sdf, float(safety_radius))[0])
        jerk_ratio = None
        if x.shape[0] >= 4:
            y = demos.sample(n_samples, generator)  # (n, T, D)
            jerk_ratio = mean_squared_jerk(x[None]) / mean_squared_jerk(y)
    out = {
        "method": "stomp",
        "collision_free_rate": base["collision_free"],
        "safety_free_rate": safe,
        "demo_log_likelihood": base["demo_log_likelihood"],
        "mean_max_deviation": base["max_deviation"],
        "jerk": base["jerk"],
        "jerk_ratio": jerk_ratio,
        "kl_to_demos": None,
        "variance_ratio_far": None,
    }
    for key in (
        "collision_free_rate",
        "safety_free_rate",
        "demo_log_likelihood",
        "mean_max_deviation",
        "jerk",
        "jerk_ratio",
    ):
        out[key] = finite_or_none(key, out[key], warns)
    out["optimize_seconds"] = finite_or_none("optimize_seconds", result.seconds, warns)
    out["iterations"] = int(result.iterations)
    out["status"] = str(result.status)
    out["converged"] = result.status == "converged"
    out["warnings"] = warns
    return {k: out[k] for k in STOMP_METRIC_KEYS}


# --------------------------------------------------------------------------------- figures
def _np(x):
    return x.detach().to("cpu", torch.float64).numpy()


def plot_stomp_trajectory(demos, result: StompResult, scene=None):
    """The demonstrations with STOMP's start (dotted) and result (black), and the obstacles.

    Args:
        demos: `Demonstrations`, positions (K, T, D) [demos.units].
        result: `StompResult`, trajectory and initial (T, D).
        scene: optional `Scene`, drawn in the plane view (D = 2, 3: first two axes).
    Returns:
        matplotlib Figure: the plane view for D = 2, 3, else one panel per DoF over time.
    """
    from torch_demoopt.viz.figures import plot_demos

    fig = plot_demos(demos, scene)
    x, x0 = _np(result.trajectory), _np(result.initial)
    T, D = x.shape  # noqa: N806
    axes = fig.axes
    if D in (2, 3):
        ax = axes[0]
        ax.plot(x0[:, 0], x0[:, 1], ls=":", color="0.35", lw=1.5, label="STOMP start")
        ax.plot(x[:, 0], x[:, 1], color="k", lw=2.0, marker=".", label="STOMP")
        ax.legend(fontsize="x-small")
    else:
        for d, ax in enumerate(axes[:D]):
            ax.plot(range(T), x0[:, d], ls=":", color="0.35", lw=1.5, label="STOMP start")
            ax.plot(range(T), x[:, d], color="k", lw=2.0, label="STOMP")
        axes[0].legend(fontsize="x-small")
    fig.suptitle(
        f"STOMP ({result.config.noise} noise): {result.iterations} iterations, {result.status}"
    )
    return fig


def plot_stomp_curves(history: Mapping[str, torch.Tensor]):
    """cost/total, cost/obstacle and cost/smoothness of STOMP's iterate per iteration.

    Args:
        history: tag -> (iterations,) values (`StompResult.history`).
    """
    from torch_demoopt.viz.figures import _figure

    tags = [t for t in _CURVE_TAGS if t in history]
    fig, axes = _figure(max(len(tags), 1), 1, size=(6.0, 2.2 * max(len(tags), 1)))
    for ax, tag in zip(axes[:, 0], tags, strict=False):
        v = _np(torch.as_tensor(history[tag]).reshape(-1))
        ax.plot(range(1, len(v) + 1), v, marker="." if len(v) < 30 else None)
        if len(v) and v.min() > 0 and v.max() > 100 * v.min():
            ax.set_yscale("log")
        ax.set_ylabel(tag)
    axes[-1, 0].set_xlabel("iteration")
    return fig


# ------------------------------------------------------------------------------ result file
def _save(path: Path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_stomp_result(path: str | os.PathLike, map_location="cpu") -> dict:
    """Read a STOMP ``result.pt`` (format: module docstring) with ``weights_only=True``.

    Raises:
        UserInputError: missing file, unreadable, or not a STOMP result of this version.
    """
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"{path}: no such result file; give the result.pt of a STOMP run.")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not our file"
        raise UserInputError(f"{path}: cannot be read ({type(e).__name__}: {e}).") from None
    found = data.get("format") if isinstance(data, dict) else type(data).__name__
    if found != STOMP_FORMAT or data.get("version") != STOMP_VERSION:
        raise UserInputError(
            f"{path}: not a STOMP result file of version {STOMP_VERSION} (format {found!r}); "
            "our method's result.pt is read with torch_demoopt.io.load_result."
        )
    return data


# ------------------------------------------------------------------------------------ job
def run_stomp(
    conf, problem, run_dir: str | os.PathLike | None, config_dict: Mapping
) -> tuple[StompResult, dict, dict]:
    """Run STOMP on a task's problem and write the run directory (module docstring).

    Args:
        conf: the experiment config (`torch_demoopt.config.Config`); read: stomp (a
            `StompConfig`, a mapping of its fields, or None for the defaults), seed,
            scene.safety_radius, logger.{tensorboard, figures, progress}.
        problem: a task's problem (`LetterProblem`, `PickPlaceProblem`): demos, demo_dist
            (d, mean (T, D)), scene, reward_fn ((N, T, D) -> (N, T)), sdf. A ProMP stage
            (goals) is not run: STOMP gives one trajectory.
        run_dir: the job's output directory, or None to write nothing.
        config_dict: the resolved config as plain containers (stored in result.pt, hparams).
    Returns:
        (the `StompResult`, the metrics as written to metrics.json, name -> figure).
    Raises:
        UserInputError: bad stomp parameters (named ``stomp.<key>``) or problem.
    """
    from torch_demoopt.tracking import TensorBoardLogger

    run_dir = None if run_dir is None else Path(run_dir)
    cfg = stomp_config(getattr(conf, "stomp", None))
    d = problem.demo_dist
    device = d.mean.device
    eps = float(conf.scene.safety_radius)
    tb = TensorBoardLogger(run_dir, conf.logger.tensorboard)

    def callback(iteration: int, stats: dict, rollouts) -> None:
        tb.log_scalars(iteration, stats)

    try:
        result = stomp(
            d,
            problem.reward_fn,
            cfg,
            generator=torch.Generator(device=device).manual_seed(conf.seed),
            callback=callback,
            progress=conf.logger.progress,
        )
        metrics = stomp_metrics(
            result,
            d,
            problem.sdf,
            eps,
            generator=torch.Generator(device=device).manual_seed(conf.seed + 1),
        )
        for w in metrics["warnings"]:
            log.warning(w)
        metrics["units"] = metric_units(metrics, problem.demos.units)

        figs = {}
        if conf.logger.figures:
            figs = {
                "trajectory": plot_stomp_trajectory(problem.demos, result, problem.scene),
                "curves": plot_stomp_curves(result.history),
            }
        if run_dir is None:
            return result, metrics, figs
        if figs:
            from torch_demoopt.viz import render_figures, save_images

            images = render_figures(figs)
            for name, rgba in images.items():
                tb.log_image(f"figures/{name}", rgba)
            save_images(run_dir, images)
        tb.log_hparams(config_dict, metrics)
        tb.flush()

        demos = problem.demos
        payload = {
            "format": STOMP_FORMAT,
            "version": STOMP_VERSION,
            "method": "stomp",
            "trajectory": result.trajectory.detach().cpu(),
            "initial": result.initial.detach().cpu(),
            "demos": {"mean": d.mean.detach().cpu(), "covariance": d.covariance.detach().cpu()},
            "history": {str(k): v.detach().cpu() for k, v in result.history.items()},
            "status": str(result.status),
            "iterations": int(result.iterations),
            "seconds": float(result.seconds),
            "config": to_plain(config_dict or {}, "config"),
            "stomp": to_plain(dataclasses.asdict(cfg), "stomp"),
            "metrics": to_plain(metrics, "metrics"),
            "extra": to_plain(
                {
                    "demonstrations": {
                        "positions": demos.positions,
                        "names": demos.names,
                        "dof_names": demos.dof_names,
                        "units": demos.units,
                        "source": demos.source,
                    }
                },
                "extra",
            ),
        }
        # last, and only now: a run dir with these two files is a complete run
        _save(run_dir / "result.pt", payload)
        write_json(run_dir / "metrics.json", metrics)
    finally:
        tb.close()
    log.info(
        "STOMP: %s -> %s",
        ", ".join(
            f"{k}={metrics[k]}"
            for k in ("collision_free_rate", "mean_max_deviation", "jerk_ratio", "status")
        ),
        run_dir,
    )
    return result, metrics, figs
