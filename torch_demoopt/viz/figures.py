"""Figures of a run: demonstrations, per-DoF distributions, samples with obstacles, curves.

The figures of the seed's evaluation (e.g. Figs. 3.7-3.16): mean +- 2 sigma per degree of
freedom of the demonstration, initial and optimised distributions, and samples of the
optimised distribution in the workspace with the obstacles and their safety margin. The
samples figure of `make_figures` draws, beside them and on the same axes, the
demonstrations with as many samples of the demo distribution d, and its title gives the
jerk ratio (samples of q over samples of d, metrics.json's ``jerk_ratio`` estimated from the
drawn samples, so it differs from the file's 1000-sample value by sampling noise) and
KL(q || d) (exact, as in metrics.json).

With a ProMP stage (tasks with goals, seed chapter 4) two more, like Figs. 4.10-4.24:
`plot_promp_dofs`, mean +- 2 sigma per DoF of the demonstrations' ProMP (red), the
optimised ProMP (green) and the conditioned ones (blue); `plot_views`, 3-D samples in a
front (x-z) and a top (x-y) view with the obstacles read from the grid distance field
(front: silhouette along y; top: height of the highest occupied vertex), so scenes from
primitives, meshes and point clouds are drawn alike.

A joint-space run (a robot, ``space=joint``; `make_joint_figures`) has the demonstrations,
the per-joint distributions (`plot_dofs` in rad, like Figs. 3.22), the end-effector paths
of samples with the obstacles (2-D: `plot_samples`, samples red where *any sphere of the
arm* touches an obstacle; 3-D: `plot_views`) and the curves; the arm itself is animated by
`viz.animation`.

Figures are built on `matplotlib.figure.Figure` directly (Agg canvas, no pyplot state), so
they work headless and never open windows; every function returns the Figure.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.image import imsave
from matplotlib.patches import Circle, Rectangle
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.io import atomic_path

__all__ = [
    "FIGURE_NAMES",
    "JOINT_FIGURE_NAMES",
    "PROMP_FIGURE_NAMES",
    "draw_obstacles",
    "make_figures",
    "make_joint_figures",
    "make_joint_promp_figures",
    "make_promp_figures",
    "plot_curves",
    "plot_demos",
    "plot_dofs",
    "plot_promp_dofs",
    "plot_samples",
    "plot_views",
    "render_figures",
    "save_figures",
    "save_images",
]

FIGURE_NAMES = ("demos", "dofs", "samples", "curves")
PROMP_FIGURE_NAMES = ("promp_dofs", "views")  # + "blend" with promp.blend
JOINT_FIGURE_NAMES = ("demos", "dofs", "ee_paths", "curves")
_BLUES = ("tab:blue", "navy", "deepskyblue", "slateblue", "steelblue", "darkcyan")


def _figure(nrows: int = 1, ncols: int = 1, size=(6.0, 4.5), **subplots):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **subplots)
    return fig, axes


def _np(x: Tensor):
    return x.detach().to("cpu", torch.float64).numpy()


def _is_plane(D: int) -> bool:  # noqa: N803
    return D in (2, 3)


def _spans_heights(ob, z_range, eps: float) -> bool:
    """Whether a 3-D obstacle (with its safety margin) reaches into the heights z_range
    (lo, hi) of the drawn paths; True for 2-D obstacles or without z_range."""
    if z_range is None or len(ob.center) < 3:
        return True
    half = ob.radius if hasattr(ob, "radius") else ob.size[2] / 2
    return ob.center[2] + half + eps >= z_range[0] and ob.center[2] - half - eps <= z_range[1]


def draw_obstacles(ax, scene, safety_radius: float | None = None, z_range=None) -> list[int]:
    """Draw the scene's obstacles (projected on the first two axes) and their safety margin.

    Args:
        ax: matplotlib Axes in world coordinates (x, y).
        scene: `torch_demoopt.scene.Scene` (or None: nothing drawn).
        safety_radius: eps [world units]; default the scene's; the margin is dashed.
        z_range: for a 3-D scene seen from above, the (lo, hi) heights of the drawn paths:
            an obstacle whose margin lies wholly below or above them (the table top under a
            pick-and-place motion) is not drawn, so that the top view shows what the paths
            pass around, not what they pass over.
    Returns:
        the indices of the obstacles left out.
    """
    if scene is None:
        return []
    eps = scene.safety_radius if safety_radius is None else safety_radius
    drawn, skipped = 0, []
    for i, ob in enumerate(scene.obstacles):
        if not _spans_heights(ob, z_range, eps):
            skipped.append(i)
            continue
        label = "obstacle" if drawn == 0 else None
        mlabel = "safety margin" if drawn == 0 else None
        drawn += 1
        cx, cy = ob.center[0], ob.center[1]
        if hasattr(ob, "radius"):
            ax.add_patch(Circle((cx, cy), ob.radius, color="0.3", alpha=0.6, label=label))
            ax.add_patch(
                Circle((cx, cy), ob.radius + eps, fill=False, ls="--", color="0.3", label=mlabel)
            )
        else:
            sx, sy = ob.size[0], ob.size[1]
            ax.add_patch(
                Rectangle((cx - sx / 2, cy - sy / 2), sx, sy, color="0.3", alpha=0.6, label=label)
            )
            ax.add_patch(
                Rectangle(
                    (cx - sx / 2 - eps, cy - sy / 2 - eps),
                    sx + 2 * eps,
                    sy + 2 * eps,
                    fill=False,
                    ls="--",
                    color="0.3",
                    label=mlabel,
                )
            )
    return skipped


def _dof_labels(D: int, dof_names, units: str) -> list[str]:  # noqa: N803
    names = list(dof_names) if dof_names else [f"dof {d}" for d in range(D)]
    return [f"{n} [{units}]" if units else n for n in names]


def plot_demos(demos, scene=None) -> Figure:
    """The demonstrations: in the plane (D = 2, 3: first two axes) or per DoF over time.

    Args:
        demos: `Demonstrations`, positions (K, T, D) [demos.units].
        scene: optional `Scene` whose obstacles are drawn (plane view only).
    """
    x = _np(demos.positions)
    K, T, D = x.shape  # noqa: N806
    labels = _dof_labels(D, demos.dof_names, demos.units)
    if _is_plane(D):
        fig, axes = _figure()
        ax = axes[0, 0]
        for k in range(K):
            ax.plot(x[k, :, 0], x[k, :, 1], lw=1.2, label=demos.names[k] if K <= 10 else None)
        ax.plot(x[:, 0, 0], x[:, 0, 1], "k.", ms=6)
        ax.plot(x[:, -1, 0], x[:, -1, 1], "k*", ms=8)
        draw_obstacles(ax, scene)
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize="x-small")
    else:
        fig, axes = _figure(D, 1, size=(6.0, 2.0 * D))
        for d in range(D):
            for k in range(K):
                axes[d, 0].plot(range(T), x[k, :, d], lw=1.0)
            axes[d, 0].set_ylabel(labels[d])
        axes[-1, 0].set_xlabel("time step")
    fig.suptitle(f"demonstrations ({demos.source or f'K={K}'})")
    return fig


def _band(
    ax,
    g: TrajectoryGaussian,
    d: int,
    label: str,
    color,
    ls="-",
    alpha=0.2,
    fill: bool = True,
    mean_line: bool = True,
    lw: float = 1.5,
) -> None:
    mean = _np(g.mean[:, d])
    std = _np(g.variance[:, d].clamp_min(0).sqrt())
    t = range(len(mean))
    if mean_line:
        ax.plot(t, mean, ls=ls, color=color, lw=lw, label=f"{label} mean", zorder=3)
    if fill:
        ax.fill_between(
            t, mean - 2 * std, mean + 2 * std, color=color, alpha=alpha, lw=0, label=f"{label} ±2σ"
        )
    else:
        ax.plot(t, mean - 2 * std, ls=":", color=color, label=f"{label} ±2σ")
        ax.plot(t, mean + 2 * std, ls=":", color=color)


def plot_dofs(
    final: TrajectoryGaussian,
    demos: TrajectoryGaussian,
    initial: TrajectoryGaussian | None = None,
    dof_names=None,
    units: str = "",
) -> Figure:
    """Mean ± 2σ per DoF over time: demonstrations, initial and optimised distributions.

    Args:
        final, demos, initial: mean (T, D), covariance (T*D, T*D); initial optional.
        dof_names: D labels; units: unit of the positions.
    """
    D = final.D  # noqa: N806
    labels = _dof_labels(D, dof_names, units)
    fig, axes = _figure(D, 1, size=(7.0, 2.4 * D))
    same_mean = initial is not None and bool(
        torch.allclose(initial.mean, demos.mean, rtol=0, atol=1e-12 * float(demos.mean.abs().max()))
    )
    for d in range(D):
        ax = axes[d, 0]
        if initial is not None:  # the optimiser's start: d's mean, an uncorrelated covariance
            label = "initial (mean = demos')" if same_mean else "initial"
            _band(ax, initial, d, label, "tab:orange", ls="--", fill=False, mean_line=not same_mean)
        _band(ax, final, d, "optimised", "tab:blue", alpha=0.25)
        _band(ax, demos, d, "demos", "k", alpha=0.15, lw=1.2)  # on top: the reference
        ax.set_ylabel(labels[d])
    axes[-1, 0].set_xlabel("time step")
    axes[0, 0].legend(fontsize="x-small", ncol=3)
    fig.suptitle("mean ± 2σ per DoF: demonstrations, the optimiser's start and its result")
    return fig


def _hits(samples: Tensor, sdf, hit) -> np.ndarray | None:
    """(n,) numpy bool: the given `hit`, else sdf <= 0 at some step, else None."""
    if hit is not None:
        return _np(torch.as_tensor(hit).double()) > 0.5
    if sdf is not None:
        with torch.no_grad():
            return _np((sdf(samples) <= 0).any(-1).double()) > 0.5
    return None


def _sample_lines(ax, x: np.ndarray, hit, color, alpha: float, name: str) -> None:
    """(n, T, >=2) paths in the plane; red where `hit`; one legend entry per colour."""
    labelled = set()
    for i in range(x.shape[0]):
        touching = hit is not None and bool(hit[i])
        lab = f"{name}, touching" if touching else name
        ax.plot(
            x[i, :, 0],
            x[i, :, 1],
            color="tab:red" if touching else color,
            alpha=alpha,
            lw=0.8,
            label=None if lab in labelled else lab,
        )
        labelled.add(lab)


def _comparison_line(samples, reference, ref_name: str, dist, demo_dist) -> str:
    """The title line 'jerk ratio q/d = .., KL(q‖d) = .. nats' of what is given, or ""."""
    from torch_demoopt.metrics import mean_squared_jerk

    parts = []
    with torch.no_grad():
        if reference is not None and samples.shape[1] >= 4 and reference.shape[1] >= 4:
            r = mean_squared_jerk(samples) / mean_squared_jerk(reference.to(samples))
            parts.append(f"jerk ratio q/{ref_name} = {float(r):.3g}")
        if dist is not None and demo_dist is not None:
            parts.append(f"KL(q‖d) = {float(dist.kl(demo_dist)):.4g} nats")
    return ", ".join(parts)


def plot_samples(
    samples: Tensor,
    scene=None,
    mean: Tensor | None = None,
    sdf: Callable[[Tensor], Tensor] | None = None,
    demo_mean: Tensor | None = None,
    hit: Tensor | None = None,
    *,
    demos: Tensor | None = None,
    demo_samples: Tensor | None = None,
    dist: TrajectoryGaussian | None = None,
    demo_dist: TrajectoryGaussian | None = None,
    units: str = "",
    dof_names=None,
) -> Figure:
    """Samples of a distribution with the obstacles (plane view for D = 2, 3), optionally
    beside the demonstrations at the same scale.

    Args:
        samples: (n, T, D) trajectories of q [world units].
        scene: optional `Scene`, drawn with its safety margin.
        mean: optional (T, D) mean drawn on top.
        sdf: optional distance field; samples that touch an obstacle (sdf <= 0 at some
            step) are drawn red and counted in the title (q's and d's samples alike).
        demo_mean: optional (T, D) demo mean, dashed.
        hit: optional (n,) bool, which samples collide, in place of the sdf test (e.g. the
            whole arm of a robot whose end effector these samples are).
        demos: optional (K, T, D) demonstrations, black lines in a "demonstrations" panel
            left of the samples, on shared axes (for D not 2 or 3: behind the samples).
        demo_samples: optional (n', T, D) samples of the demo distribution d, grey in the
            same panel; the jerk ratio of the title is of `samples` over these (over
            `demos` when only those are given).
        dist, demo_dist: optional q and d as trajectory Gaussians; with both, the title
            gives KL(q || d) [nats].
        units: unit of the positions, in the axis labels.
        dof_names: D axis names (default x, y, z in the plane, else dof 0 ..).
    """
    x = _np(samples)
    n, T, D = x.shape  # noqa: N806
    hit = _hits(samples, sdf, hit)
    colors = ["tab:red" if hit is not None and hit[i] else "tab:blue" for i in range(n)]
    reference = demo_samples if demo_samples is not None else demos
    ref_hit = None if demo_samples is None or sdf is None else _hits(demo_samples, sdf, None)
    beside = reference is not None
    names = dof_names if dof_names else (("x", "y", "z")[:D] if _is_plane(D) else None)
    labels = _dof_labels(D, names, units)
    z_range, skipped = None, []
    if D == 3:  # the heights of everything drawn from above
        zs = [x[..., 2]] + [_np(r)[..., 2] for r in (demos, demo_samples) if r is not None]
        z_range = (min(float(z.min()) for z in zs), max(float(z.max()) for z in zs))
    if _is_plane(D):
        if beside:
            fig, axes = _figure(1, 2, size=(10.0, 5.2), sharex=True, sharey=True)
            ref_ax, ax = axes[0, 0], axes[0, 1]
        else:
            fig, axes = _figure()
            ref_ax, ax = None, axes[0, 0]
        _sample_lines(ax, x, hit, "tab:blue", 0.25, "sample of q")
        if ref_ax is not None:
            if demo_samples is not None:
                _sample_lines(ref_ax, _np(demo_samples), ref_hit, "0.55", 0.3, "sample of d")
            if demos is not None:
                z = _np(demos)
                for k in range(z.shape[0]):
                    lab = "demonstration" if k == 0 else None
                    ref_ax.plot(z[k, :, 0], z[k, :, 1], color="k", lw=1.0, label=lab)
        for a in (ax, ref_ax):
            if a is None:
                continue
            if demo_mean is not None:
                m = _np(demo_mean)
                a.plot(m[:, 0], m[:, 1], "k--", lw=1.5, label="demo mean")
            if a is ax and mean is not None:
                m = _np(mean)
                ax.plot(m[:, 0], m[:, 1], color="navy", lw=2.0, label="optimised mean")
            skipped = draw_obstacles(a, scene, z_range=z_range)
            a.set_xlabel(labels[0])
            a.set_ylabel(labels[1])
            a.legend(fontsize="x-small")
        if ref_ax is None:
            ax.set_aspect("equal", adjustable="datalim")
        else:
            # "datalim" is refused for axes shared in x and y; "box" keeps both equal
            ax.set_aspect("equal", adjustable="box")
            ref_ax.set_aspect("equal", adjustable="box")
            k = "" if demos is None else f"{demos.shape[0]} demonstrations"
            if demo_samples is not None:
                nd = f"{demo_samples.shape[0]} samples of d"
                if ref_hit is not None:
                    nd += f" ({int(ref_hit.sum())} touching)"
                k = f"{k} + {nd}" if k else nd
            ref_ax.set_title(k, fontsize="medium")
            touching = "" if hit is None else f" ({int(hit.sum())} touching)"
            ax.set_title(f"optimised: {n} samples of q{touching}", fontsize="medium")
        if skipped:
            (ref_ax or ax).annotate(
                f"seen from above; not drawn: {len(skipped)} obstacle(s) wholly below or "
                "above every path (e.g. the table top)",
                (0.01, 0.01),
                xycoords="figure fraction",
                fontsize="x-small",
                color="0.35",
            )
    else:
        fig, axes = _figure(D, 1, size=(6.0, 2.0 * D))
        for d in range(D):
            if demo_samples is not None:
                y = _np(demo_samples)
                for i in range(y.shape[0]):
                    axes[d, 0].plot(range(T), y[i, :, d], color="0.55", alpha=0.3, lw=0.8)
            if demos is not None:
                z = _np(demos)
                for k in range(z.shape[0]):
                    axes[d, 0].plot(range(z.shape[1]), z[k, :, d], color="k", lw=1.0)
            for i in range(n):
                axes[d, 0].plot(range(T), x[i, :, d], color=colors[i], alpha=0.25, lw=0.8)
            if units or dof_names:
                axes[d, 0].set_ylabel(labels[d])
        axes[-1, 0].set_xlabel("time step")
    title = f"{n} samples" + (" of the optimised distribution q" if beside else "")
    if hit is not None:
        title += f", {int(hit.sum())} touching an obstacle (red)"
    if beside and not _is_plane(D):
        title += " (blue); demonstrations black" + (
            ", samples of d grey" if demo_samples is not None else ""
        )
    line = _comparison_line(
        samples, reference, "d" if demo_samples is not None else "demos", dist, demo_dist
    )
    fig.suptitle(f"{title}\n{line}" if line else title)
    return fig


#: readable axis labels of the TensorBoard tags `plot_curves` draws
CURVE_LABELS = {
    "reward/mean": "mean reward of the rollouts",
    "kl/demos": "KL(q_i ‖ d) [nats]",
    "cost/obstacle": "obstacle cost (eq. 3.2)",
}


def plot_curves(
    history: Mapping[str, Tensor], final_kl: float | None = None, units: str = ""
) -> Figure:
    """Per-iteration curves: reward/mean, kl/demos (and cost/obstacle if present).

    Args:
        history: tag -> (iterations,) values, as in `OptimizationResult.history`.
        final_kl: KL(q || d) of the result [nats] (metrics.json ``kl_to_demos``), drawn as a
            line beside the iterates' KL: the result is the average of the last iterates
            (or, with windows, their merge), so its KL differs from the last iterate's.
        units: the positions' unit, for the obstacle cost [units x steps].
    """
    tags = [t for t in ("reward/mean", "kl/demos", "cost/obstacle") if t in history]
    fig, axes = _figure(max(len(tags), 1), 1, size=(6.0, 2.2 * max(len(tags), 1)))
    for ax, tag in zip(axes[:, 0], tags, strict=False):
        v = _np(torch.as_tensor(history[tag]).reshape(-1))
        ax.plot(
            range(1, len(v) + 1), v, marker="." if len(v) < 30 else None, label=f"iterate ({tag})"
        )
        if tag == "kl/demos" and len(v) and v.min() > 0:
            ax.set_yscale("log")  # it falls by orders of magnitude from the start
        if tag == "kl/demos" and final_kl is not None:
            ax.axhline(
                final_kl,
                color="tab:green",
                ls="--",
                lw=1.2,
                label=f"result: {final_kl:.4g} (metrics.json kl_to_demos)",
            )
        label = CURVE_LABELS.get(tag, tag)
        if tag == "cost/obstacle" and units:
            label += f" [{units} × steps]"
        ax.set_ylabel(label, fontsize="small")
        ax.legend(fontsize="x-small")
    axes[-1, 0].set_xlabel("iteration")
    fig.suptitle("the optimisation, per iteration (TensorBoard tag in the legend)")
    return fig


def make_figures(
    demos,
    result,
    scene=None,
    samples: Tensor | None = None,
    sdf=None,
    demo_samples: Tensor | None = None,
) -> dict:
    """The four figures of a run, keyed by `FIGURE_NAMES`.

    Args:
        demos: `Demonstrations` (positions (K, T, D)).
        result: `OptimizationResult` or `LoadedResult` (final, demos, initial, history).
        scene: optional `Scene`.
        samples: (n, T, D) samples of result.final for the samples figure (default: 100
            drawn with a fixed seed).
        sdf: optional distance field to mark colliding samples.
        demo_samples: (n', T, D) samples of result.demos drawn beside them with the
            demonstrations, and the denominator of the title's jerk ratio (default: as
            many as `samples`, drawn with a fixed seed of their own).
    """
    if samples is None:
        g = torch.Generator(device=result.final.mean.device).manual_seed(0)
        samples = result.final.sample(100, g)
    if demo_samples is None:
        g = torch.Generator(device=result.demos.mean.device).manual_seed(1)
        demo_samples = result.demos.sample(samples.shape[0], g)
    return {
        "demos": plot_demos(demos, scene),
        "dofs": plot_dofs(result.final, result.demos, result.initial, demos.dof_names, demos.units),
        "samples": plot_samples(
            samples,
            scene,
            result.final.mean,
            sdf,
            result.demos.mean,
            demos=demos.positions,
            demo_samples=demo_samples,
            dist=result.final,
            demo_dist=result.demos,
            units=demos.units,
            dof_names=demos.dof_names,
        ),
        "curves": plot_curves(result.history, _final_kl(result), demos.units),
    }


def _final_kl(result) -> float | None:
    """KL(final || demos) of a result [nats], as metrics.json's kl_to_demos, or None."""
    try:
        with torch.no_grad():
            return float(result.final.kl(result.demos))
    except (RuntimeError, ValueError):  # a covariance that is not positive definite
        return None


def make_joint_figures(
    demos,
    result,
    problem,
    task_problem,
    samples: Tensor,
    goals: Tensor | None = None,
) -> dict:
    """The figures of a joint-space run, keyed by `JOINT_FIGURE_NAMES`.

    Args:
        demos: the task's `Demonstrations` (positions (K, T, dim) [world units]).
        result: the `OptimizationResult` (normalised joint space).
        problem: the `JointSpaceProblem` (normalisation, robot, spheres, base, sdf).
        task_problem: the task's problem (scene, sdf).
        samples: (n, T, D) samples of ``result.final`` (normalised) to draw.
        goals: optional (B, dim) goals, crosses in the 3-D views.
    """
    from torch_demoopt.costs.joint_limits import clip_to_limits
    from torch_demoopt.costs.robot_obstacle import robot_collision_free

    joint = problem.joint_distribution
    q = clip_to_limits(problem.normalization.to_joint(samples), problem.lower, problem.upper)
    with torch.no_grad():
        hit = ~robot_collision_free(q, problem.spheres, problem.base.sdf_in_base(problem.sdf))
        ee = problem.to_task_space(q, normalized=False)  # (n, T, dim)
        ee_mean = problem.to_task_space(result.final.mean)
    names = list(problem.robot.joint_names)
    dim = ee.shape[-1]
    if dim == 3:
        paths = plot_views(
            {"end effector of the optimised distribution": ee},
            task_problem.sdf,
            demos.positions,
            None if goals is None else {f"box {i + 1}": g for i, g in enumerate(goals)},
            ee_mean,
            demos.units,
            title=f"{ee.shape[0]} end-effector paths of the optimised joint-space distribution, "
            f"{int(hit.sum())} with the arm touching an obstacle",
        )
    else:
        paths = plot_samples(ee, task_problem.scene, ee_mean, None, demos.positions.mean(0), hit)
        paths.suptitle(
            f"{ee.shape[0]} end-effector paths, {int(hit.sum())} with the arm touching an "
            "obstacle (red)"
        )
    return {
        "demos": plot_demos(demos, task_problem.scene),
        "dofs": plot_dofs(
            joint(result.final), joint(result.demos), joint(result.initial), names, "rad"
        ),
        "ee_paths": paths,
        "curves": plot_curves(result.history, _final_kl(result), demos.units),
    }


def plot_promp_dofs(
    demos: TrajectoryGaussian,
    optimised: TrajectoryGaussian,
    conditioned: Mapping[str, TrajectoryGaussian],
    goals: Mapping[str, Tensor] | None = None,
    dof_names=None,
    units: str = "",
) -> Figure:
    """Per-DoF mean ± 2σ: demonstrations (red), optimised (green), conditioned (blue).

    Args:
        demos, optimised: trajectory Gaussians, mean (T, D), covariance (T*D, T*D), e.g. of
            the demos' and the optimised ProMP (eq. 2.15).
        conditioned: name ("box_4") -> trajectory Gaussian of a conditioned ProMP.
        goals: name -> (D,) goal, drawn as a cross at the last step.
        dof_names: D labels; units: unit of the positions.
    """
    D = optimised.D  # noqa: N806
    labels = _dof_labels(D, dof_names, units)
    fig, axes = _figure(D, 1, size=(7.0, 2.4 * D))
    for d in range(D):
        ax = axes[d, 0]
        _band(ax, demos, d, "demos", "tab:red", alpha=0.2)
        _band(ax, optimised, d, "optimised", "tab:green", alpha=0.25)
        for i, (name, g) in enumerate(conditioned.items()):
            _band(ax, g, d, _conditioned_name(name), _BLUES[i % len(_BLUES)], alpha=0.3)
            if goals is not None and name in goals:
                ax.plot([g.T - 1], [float(goals[name][d])], "kx", ms=8)
        ax.set_ylabel(labels[d])
    axes[-1, 0].set_xlabel("time step")
    axes[0, 0].legend(fontsize="x-small", ncol=2)
    crosses = " (x)" if goals else ""  # joint space: the goals are hand positions, not drawn
    fig.suptitle(
        "ProMPs, mean ± 2σ per DoF: of the demonstrations, of the optimised\n"
        f"distribution, and conditioned on the goals{crosses}"
    )
    return fig


def _occupancy(sdf) -> tuple:
    """(Z, Y, X) numpy bool occupancy and the grid axes (x, y, z) of a 3-D GridSDF."""
    import numpy as np

    occ = _np(sdf.values) <= 0.0
    lo, hi = _np(sdf.lower), _np(sdf.upper)
    axes = [np.linspace(lo[a], hi[a], n) for a, n in enumerate(sdf.resolution)]
    return occ, axes


def _voxels(ax, occ, axes_xyz, floor: float | None = None, cells: int = 24) -> None:
    """The occupied cells of a (Z, Y, X) occupancy grid on a 3-D Axes, at most `cells` per
    axis (a cell is drawn when any grid vertex in it is occupied). Cells wholly at or below
    `floor` (the table top) are drawn as one flat outline at that height instead, so that
    the paths above it stay visible."""
    import numpy as np

    xs, ys, zs = axes_xyz
    if floor is not None:
        low = zs <= floor + 1e-9  # (Z,) the grid's heights at or below the table top
        base = occ[low].any(axis=0)  # (Y, X)
        occ = occ & ~low[:, None, None]
        if base.any():
            iy, ix = np.nonzero(base)
            x0, x1, y0, y1 = xs[ix.min()], xs[ix.max()], ys[iy.min()], ys[iy.max()]
            ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], [floor] * 5, color="0.4", lw=1)
    steps = [max(1, -(-n // cells)) for n in occ.shape]  # ceil: (Z, Y, X)
    nz, ny, nx = (-(-n // k) for n, k in zip(occ.shape, steps, strict=True))
    pad = np.zeros((nz * steps[0], ny * steps[1], nx * steps[2]), dtype=bool)
    pad[: occ.shape[0], : occ.shape[1], : occ.shape[2]] = occ
    coarse = pad.reshape(nz, steps[0], ny, steps[1], nx, steps[2]).any(axis=(1, 3, 5))

    def edges(v, k, n):
        return v[np.minimum(np.arange(n + 1) * k, len(v) - 1)]

    ex, ey, ez = edges(xs, steps[2], nx), edges(ys, steps[1], ny), edges(zs, steps[0], nz)
    gx, gy, gz = np.meshgrid(ex, ey, ez, indexing="ij")
    ax.voxels(
        gx,
        gy,
        gz,
        coarse.transpose(2, 1, 0),
        facecolor="0.6",
        edgecolor="0.45",
        alpha=0.25,
        linewidth=0.2,
    )


def plot_views(
    samples: Mapping[str, Tensor],
    sdf=None,
    demos: Tensor | None = None,
    goals: Mapping[str, Tensor] | None = None,
    mean: Tensor | None = None,
    units: str = "",
    title: str | None = None,
    means: Mapping[str, tuple[Tensor, str, str]] | None = None,
) -> Figure:
    """Front (x-z), top (x-y) and 3-D views of 3-D trajectories with the obstacles.

    Args:
        samples: name -> (n, T, 3) trajectories [world units], one colour per entry (the
            name is its legend entry, e.g. "ProMP conditioned on box 4").
        sdf: optional 3-D `GridSDF`; its occupied vertices (sdf <= 0) are drawn: front view
            as the silhouette along y, top view shaded by the height of the highest one (the
            lowest surface, the table top, is left white), 3-D view as cells.
        demos: optional (K, T, 3) demonstrations, thin red lines.
        goals: optional name -> (3,) goal, drawn as crosses with their names.
        mean: optional (T, 3) optimised mean, green.
        units: unit of the positions, in the axis labels.
        title: the figure's title (default: what is drawn).
        means: optional name -> ((T, 3) path, colour, line style), thick lines on top.
    """
    import numpy as np

    fig = Figure(figsize=(16.0, 4.9), layout="constrained")
    FigureCanvasAgg(fig)
    front = fig.add_subplot(1, 3, 1)
    top = fig.add_subplot(1, 3, 2)
    view = fig.add_subplot(1, 3, 3, projection="3d")
    if sdf is not None and getattr(sdf, "dim", 0) == 3:
        occ, (xs, ys, zs) = _occupancy(sdf)
        sil = occ.any(axis=1)  # (Z, X)
        front.imshow(
            sil,
            origin="lower",
            extent=(xs[0], xs[-1], zs[0], zs[-1]),
            cmap="Greys",
            vmin=0,
            vmax=2.5,
            aspect="auto",
            interpolation="nearest",
        )
        has = occ.any(axis=0)  # (Y, X)
        height = np.where(has, zs[(occ.shape[0] - 1) - np.argmax(occ[::-1], axis=0)], np.nan)
        lo = float(np.nanmin(height)) if has.any() else 0.0
        hi = float(np.nanmax(height)) if has.any() else 1.0
        top.imshow(
            height,
            origin="lower",
            extent=(xs[0], xs[-1], ys[0], ys[-1]),
            cmap="Greys",
            # grey levels from the lowest to a bit above the highest surface; any sign
            vmin=lo,
            vmax=lo + 1.6 * (hi - lo) + 1e-9,
            aspect="auto",
            interpolation="nearest",
        )
        _voxels(view, occ, (xs, ys, zs), floor=lo)

    def lines(x, color, lw, alpha, label):
        for j in range(x.shape[0]):
            lab = label if j == 0 else None
            front.plot(x[j, :, 0], x[j, :, 2], color=color, lw=lw, alpha=alpha, label=lab)
            top.plot(x[j, :, 0], x[j, :, 1], color=color, lw=lw, alpha=alpha, label=lab)
            view.plot(x[j, :, 0], x[j, :, 1], x[j, :, 2], color=color, lw=lw, alpha=alpha)

    if demos is not None:
        lines(_np(demos), "tab:red", 0.8, 0.8, "demonstrations")
    for i, (name, xs_) in enumerate(samples.items()):
        x = _np(xs_)
        lines(x, _BLUES[i % len(_BLUES)], 0.6, 0.25, f"{name} ({x.shape[0]} samples)")
    if mean is not None:
        lines(_np(mean)[None], "tab:green", 2.0, 1.0, "optimised mean")
    for name, (path, color, style) in (means or {}).items():
        x = _np(path)
        for ax, (a, b) in ((front, (0, 2)), (top, (0, 1))):
            ax.plot(x[:, a], x[:, b], color=color, ls=style, lw=2.0, label=name)
        view.plot(x[:, 0], x[:, 1], x[:, 2], color=color, ls=style, lw=2.0)
    if goals is not None:
        for name, g in goals.items():
            gv = _np(torch.as_tensor(g))
            label = name.replace("_", " ")
            for ax, (a, b) in ((front, (0, 2)), (top, (0, 1))):
                ax.plot(gv[a], gv[b], "kx", ms=8)
                ax.annotate(
                    label,
                    (gv[a], gv[b]),
                    xytext=(4, 4),
                    textcoords="offset points",
                    fontsize="x-small",
                )
            view.scatter([gv[0]], [gv[1]], [gv[2]], marker="x", color="k", s=40)
    u = f" [{units}]" if units else ""
    front.set(xlabel=f"x{u}", ylabel=f"z{u}", title="front view (x-z)")
    top.set(xlabel=f"x{u}", ylabel=f"y{u}", title="top view (x-y), grey: height of the obstacles")
    view.set(xlabel=f"x{u}", ylabel=f"y{u}", zlabel=f"z{u}", title="3-D view")
    try:
        view.set_aspect("equal")
    except (NotImplementedError, ValueError):  # older matplotlib
        pass
    view.view_init(elev=28, azim=-60)
    # below the axes: inside, it hid either the start or a goal
    top.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    if title is None:
        names = list(samples)
        prefix = "ProMP conditioned on "
        if len(names) > 2 and all(n.startswith(prefix) for n in names):
            what = "ProMPs conditioned on " + ", ".join(n[len(prefix) :] for n in names)
        else:
            what = ", ".join(names) or "paths"
        title = f"{what}: demonstrations red, optimised mean green, goals x"
    fig.suptitle(title)
    return fig


def make_promp_figures(
    demos,
    stage,
    T: int,
    sdf=None,
    generator: torch.Generator | None = None,
    n: int = 50,
) -> dict:
    """The ProMP figures of a run, keyed by `PROMP_FIGURE_NAMES`.

    Args:
        demos: `Demonstrations` (positions (K, T, 3)).
        stage: `torch_demoopt.promp.pipeline.ProMPStage`.
        T: time steps at which the ProMPs are drawn.
        sdf: optional 3-D grid distance field for the views.
        generator: randomness of the drawn samples.
        n: samples per conditioned ProMP in the views.
    """
    from torch_demoopt.promp.pipeline import trajectory_gaussian

    opt = trajectory_gaussian(stage.optimised, T)
    cond = {k: trajectory_gaussian(p, T) for k, p in stage.conditioned.items()}
    samples = {_conditioned_name(k): g.sample(n, generator) for k, g in cond.items()}
    figs = {}
    for k in stage.blended:  # a goal switch (promp.blend)
        figs["blend"] = plot_blend(stage, k, T, sdf, demos.positions, demos.units, generator, n)
    return figs | {
        "promp_dofs": plot_promp_dofs(
            trajectory_gaussian(stage.demos, T),
            opt,
            cond,
            stage.goals,
            demos.dof_names,
            demos.units,
        ),
        "views": plot_views(samples, sdf, demos.positions, stage.goals, opt.mean, demos.units),
    }


def plot_blend(
    stage,
    key: str,
    T: int,  # noqa: N803
    sdf,
    demos,
    units: str,
    generator=None,
    n: int = 50,
    to_world=None,
):
    """The goal switch ``stage.blended[key]`` (promp.blend): its samples, its mean with the
    switch marked (orange: the part inside [at - width/2, at + width/2]) and the means of
    the two ProMPs it blends (dashed), in the views of `plot_views`, drawn at
    max(T, 100) phases (a ProMP is continuous; the switch spans only a few of T steps).

    Args:
        to_world: maps (..., T, D) ProMP paths to (..., T, 3) positions (joint space: the
            end effector by forward kinematics); None: they are positions already.
    """
    from torch_demoopt.promp.pipeline import goal_key, trajectory_gaussian

    def world(x):
        with torch.no_grad():
            return x if to_world is None else to_world(x)

    settings = stage.blend
    a, b = (goal_key(settings[k]) for k in ("from", "to"))
    T = max(T, 100)  # noqa: N806
    blended = trajectory_gaussian(stage.blended[key], T)
    mean = world(blended.mean)
    z = torch.linspace(0.0, 1.0, T, dtype=mean.dtype, device=mean.device)
    inside = (z - settings["at"]).abs() <= settings["width"] / 2
    means = {
        f"mean given {k.replace('_', ' ')}": (
            world(trajectory_gaussian(stage.conditioned[k], T).mean),
            color,
            "--",
        )
        for k, color in ((a, "navy"), (b, "purple"))
    }
    means["blend mean"] = (mean, "black", "-")
    if bool(inside.any()):
        means["switch"] = (mean[inside], "tab:orange", "-")
    where = f"{a.replace('_', ' ')} -> {b.replace('_', ' ')}"
    return plot_views(
        {f"blend {where}": world(blended.sample(n, generator))},
        sdf,
        demos,
        {k: stage.goals[k] for k in (a, b)},
        None,
        units,
        title=(
            f"goal switch {where} at phase {settings['at']:g} (over {settings['width']:g}): "
            "samples blue, blend mean black, switch orange"
        ),
        means=means,
    )


def _conditioned_name(key: str) -> str:
    """ "box_4" -> "ProMP conditioned on box 4"."""
    return f"ProMP conditioned on {key.replace('_', ' ')}"


def make_joint_promp_figures(
    demos,
    stage,
    problem,
    T: int,  # noqa: N803
    generator: torch.Generator | None = None,
    n: int = 50,
) -> dict:
    """The ProMP figures of a joint-space run, keyed by `PROMP_FIGURE_NAMES`: the joint-space
    ProMPs per joint [rad], and the end-effector paths of the conditioned ones in views.

    Args:
        demos: the task's `Demonstrations` (positions (K, T, 3)).
        stage: the joint-space `ProMPStage` (its goals are end-effector positions).
        problem: the `JointSpaceProblem` (forward kinematics, limits, sdf).
        T: time steps at which the ProMPs are drawn.
        generator: randomness of the drawn samples.
        n: samples per conditioned ProMP in the views.
    """
    from torch_demoopt.promp.pipeline import trajectory_gaussian

    opt = trajectory_gaussian(stage.optimised, T)
    cond = {k: trajectory_gaussian(p, T) for k, p in stage.conditioned.items()}
    with torch.no_grad():
        ee = {
            _conditioned_name(k): problem.to_task_space(g.sample(n, generator), normalized=False)
            for k, g in cond.items()
        }
        ee_opt = problem.to_task_space(opt.mean, normalized=False)
    figs = {}
    for k in stage.blended:  # a goal switch (promp.blend), its end effector
        figs["blend"] = plot_blend(
            stage,
            k,
            T,
            problem.sdf,
            demos.positions,
            demos.units,
            generator,
            n,
            lambda q: problem.to_task_space(q, normalized=False),
        )
    return figs | {
        "promp_dofs": plot_promp_dofs(
            trajectory_gaussian(stage.demos, T),
            opt,
            cond,
            None,
            list(problem.robot.joint_names),
            "rad",
        ),
        "views": plot_views(ee, problem.sdf, demos.positions, stage.goals, ee_opt, demos.units),
    }


def render_figures(figures: Mapping[str, Figure], dpi: int = 110) -> dict[str, np.ndarray]:
    """Draw each figure once on its Agg canvas at `dpi`.

    Returns:
        name -> (H, W, 4) uint8 RGBA pixels. The PNG files and the TensorBoard images are
        both made from these, so a figure is laid out and rasterised once, not twice
        (constrained layout is most of a figure's cost; drawing the default job's six
        figures once instead of twice saves about 0.5 s of their 3 s).
    """
    out = {}
    for name, fig in figures.items():
        canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
        old_dpi = fig.dpi
        fig.set_dpi(dpi)
        try:
            canvas.draw()
            out[name] = np.array(canvas.buffer_rgba())  # a copy: the buffer is reused
        finally:
            fig.set_dpi(old_dpi)
    return out


def save_images(run_dir: str | os.PathLike, images: Mapping[str, np.ndarray]) -> dict[str, Path]:
    """Write each (H, W, 4) uint8 image to ``<run_dir>/<name>.png`` atomically.

    Returns:
        name -> path written.
    """
    out = {}
    for name, rgba in images.items():
        path = Path(run_dir) / f"{name}.png"
        with atomic_path(path) as tmp:
            imsave(tmp, rgba, format="png")
        out[name] = path
    return out


def save_figures(
    run_dir: str | os.PathLike, figures: Mapping[str, Figure], dpi: int = 110
) -> dict[str, Path]:
    """Write each figure to ``<run_dir>/<name>.png`` atomically (`render_figures`).

    Returns:
        name -> path written.
    """
    return save_images(run_dir, render_figures(figures, dpi))
