"""Figures (viz/) and the TensorBoard logger (tracking/)."""

from types import SimpleNamespace

import pytest
import torch
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from torch_demoopt.demos import Demonstrations
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.scene import Scene
from torch_demoopt.tracking import TensorBoardLogger, flatten_hparams
from torch_demoopt.viz import (
    FIGURE_NAMES,
    make_figures,
    plot_curves,
    plot_demos,
    plot_dofs,
    plot_samples,
    render_figures,
    save_figures,
    save_images,
)

T = 10
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def problem(D):  # noqa: N803
    g = torch.Generator().manual_seed(0)
    x = torch.randn(4, T, D, generator=g, dtype=torch.float64).cumsum(1)
    demos = Demonstrations(x, units="mm")
    dist = TrajectoryGaussian(x.mean(0), torch.eye(T * D, dtype=torch.float64))
    result = SimpleNamespace(
        final=dist,
        demos=dist,
        initial=dist,
        history={
            "reward/mean": torch.tensor([-2.0, -1.0]),
            "kl/demos": torch.tensor([1.0, 0.5]),
            "cost/obstacle": torch.tensor([3.0, 1.0]),
        },
    )
    return demos, result


@pytest.mark.parametrize("D", [1, 2, 3])
def test_figures_are_figures_and_save_as_png(tmp_path, D):  # noqa: N803
    demos, result = problem(D)
    scene = None
    if D in (2, 3):
        scene = Scene.from_config(
            [
                {"kind": "sphere", "center": [0.0] * D, "radius": 1.0},
                {"kind": "box", "center": [3.0] * D, "size": [1.0] * D},
            ],
            D,
            0.5,
        )
    figs = make_figures(demos, result, scene)
    assert tuple(figs) == FIGURE_NAMES
    assert all(isinstance(f, Figure) for f in figs.values())
    paths = save_figures(tmp_path, figs)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{n}.png" for n in FIGURE_NAMES)
    for p in paths.values():
        assert p.read_bytes()[:8] == PNG_MAGIC


def test_a_figure_is_drawn_once_into_the_png_and_the_tensorboard_image(tmp_path):
    from matplotlib.image import imread
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    demos, _ = problem(2)
    fig = plot_demos(demos)
    width, height = fig.get_size_inches()
    images = render_figures({"demos": fig}, dpi=50)
    rgba = images["demos"]
    assert rgba.dtype.name == "uint8" and rgba.shape == (round(height * 50), round(width * 50), 4)
    assert fig.dpi == 100  # the figure's own dpi is left as it was
    assert rgba[..., :3].min() < 128  # something dark was drawn on the white page
    path = save_images(tmp_path, images)["demos"]
    back = imread(path)  # floats in [0, 1]
    assert back.shape == rgba.shape
    assert (abs(back * 255 - rgba) <= 1).all()  # the file holds exactly these pixels
    with TensorBoardLogger(tmp_path / "tb", enabled=True) as log:
        log.log_image("figures/demos", rgba)
    acc = EventAccumulator(str(tmp_path / "tb"), size_guidance={"images": 0})
    acc.Reload()
    (event,) = acc.Images("figures/demos")
    assert (event.width, event.height) == (rgba.shape[1], rgba.shape[0])


def test_obstacles_and_safety_margin_are_drawn():
    demos, _ = problem(2)
    scene = Scene.from_config(
        [
            {"kind": "circle", "center": [1.0, 2.0], "radius": 1.5},
            {"kind": "box", "center": [3.0, 0.0], "size": [2.0, 1.0]},
        ],
        2,
        0.5,
    )
    ax = plot_demos(demos, scene).axes[0]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    rects = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert sorted(c.radius for c in circles) == [1.5, 2.0]  # obstacle and obstacle + eps
    assert sorted((r.get_width(), r.get_height()) for r in rects) == [(2.0, 1.0), (3.0, 2.0)]


def test_samples_figure_counts_colliding_samples():
    x = torch.zeros(5, T, 2, dtype=torch.float64)
    x[:2, 4, 1] = -1.0  # two samples dip below the wall y = -0.5

    def sdf(p):
        return p[..., 1] + 0.5

    fig = plot_samples(x, None, x[0], sdf)
    assert "2 touching" in fig.texts[0].get_text()
    assert len(fig.axes[0].lines) == 5 + 1  # samples + mean


def test_dof_and_curve_figures_have_one_axis_per_item():
    demos, result = problem(3)
    assert len(plot_dofs(result.final, result.demos, result.initial).axes) == 3
    assert len(plot_curves(result.history).axes) == 3
    assert len(plot_curves({"reward/mean": torch.tensor([1.0])}).axes) == 1


def test_flatten_hparams():
    flat = flatten_hparams(
        {
            "optimizer": {"B": 1.0, "samples": 40},
            "task": {"demos": None},
            "scene": {"obstacles": [{"kind": "circle", "radius": 3}]},
            "seed": 1,
        }
    )
    assert flat == {
        "optimizer.B": 1.0,
        "optimizer.samples": 40,
        "task.demos": "null",
        "scene.obstacles": '[{"kind": "circle", "radius": 3}]',
        "seed": 1,
    }


def test_logger_writes_scalars_figures_and_hparams(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    demos, result = problem(2)
    log = TensorBoardLogger(tmp_path, enabled=True)
    assert list(tmp_path.iterdir()) == []  # nothing written before the first call
    for it, (r, c) in enumerate([(-2.0, 3.0), (-1.0, 1.0)]):
        log.log_scalars(it, {"reward/mean": r, "cost/obstacle": c, "reps/eta": float("nan")})
    log.log_figure("figures/demos", plot_demos(demos))
    log.log_hparams(
        {"optimizer": {"B": 1.0}},
        {"kl_to_demos": 2.5, "converged": True, "variance_ratio_far": None, "status": "x"},
    )
    log.close()
    assert any(p.name.startswith("events.out.tfevents") for p in tmp_path.iterdir())
    assert all(p.is_file() for p in tmp_path.iterdir())  # hparams: same run, no subfolder

    acc = EventAccumulator(str(tmp_path), size_guidance={"images": 0, "scalars": 0})
    acc.Reload()
    tags = acc.Tags()
    assert [(s.step, s.value) for s in acc.Scalars("reward/mean")] == [(0, -2.0), (1, -1.0)]
    assert [s.value for s in acc.Scalars("cost/obstacle")] == [3.0, 1.0]
    assert "reps/eta" not in tags["scalars"]  # non-finite values are skipped
    assert "figures/demos" in tags["images"]
    assert acc.Scalars("metrics/kl_to_demos")[0].value == 2.5
    assert acc.Scalars("metrics/converged")[0].value == 1.0
    assert "metrics/variance_ratio_far" not in tags["scalars"]


def test_disabled_logger_writes_nothing(tmp_path):
    demos, _ = problem(2)
    with TensorBoardLogger(tmp_path, enabled=False) as log:
        log.log_scalars(0, {"reward/mean": 1.0})
        log.log_figure("figures/demos", plot_demos(demos))
        log.log_hparams({"a": 1}, {"m": 1.0})
    assert list(tmp_path.iterdir()) == []


def test_views_handle_obstacles_below_zero_height():
    """Regression: a scene whose only obstacle lies below z = 0 (a table top) crashed."""
    import torch

    from torch_demoopt.scene import Box, GridSDF
    from torch_demoopt.viz.figures import plot_views

    table = Box(center=(0.0, 0.0, -0.05), size=(1.0, 1.0, 0.1))
    sdf = GridSDF.from_primitives([table], (-0.6, -0.6, -0.2), (0.6, 0.6, 0.4), 24)
    samples = {"optimised": torch.zeros(3, 5, 3, dtype=torch.float64) + 0.1}
    fig = plot_views(samples, sdf=sdf)
    assert len(fig.axes) >= 2


def test_samples_beside_the_demos_on_shared_axes_with_jerk_ratio_and_kl():
    from torch_demoopt.metrics import mean_squared_jerk

    g = torch.Generator().manual_seed(3)
    demos = torch.randn(4, T, 2, generator=g, dtype=torch.float64).cumsum(1)
    d = TrajectoryGaussian(demos.mean(0), torch.eye(T * 2, dtype=torch.float64))
    q = TrajectoryGaussian(demos.mean(0) + 0.5, 0.25 * torch.eye(T * 2, dtype=torch.float64))
    x, y = q.sample(30, g), d.sample(20, g)
    y[:3, 5, 1] = -100.0  # three samples of d dip below the wall y = -50

    def sdf(p):
        return p[..., 1] + 50.0

    fig = plot_samples(
        x,
        None,
        q.mean,
        sdf,
        d.mean,
        demos=demos,
        demo_samples=y,
        dist=q,
        demo_dist=d,
        units="mm",
    )
    ref_ax, ax = fig.axes[:2]
    assert ref_ax.get_shared_x_axes().joined(ref_ax, ax)
    assert ref_ax.get_shared_y_axes().joined(ref_ax, ax)
    fig.canvas.draw()
    assert ref_ax.get_xlim() == ax.get_xlim() and ref_ax.get_ylim() == ax.get_ylim()
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [mm]", "y [mm]")
    assert len(ref_ax.lines) == 20 + 4 + 1  # samples of d, demonstrations, demo mean
    assert len(ax.lines) == 30 + 1 + 1  # samples of q, demo mean, mean
    assert "3 touching" in ref_ax.get_title() and "0 touching" in ax.get_title()
    title = fig.texts[0].get_text()
    jerk = float(mean_squared_jerk(x) / mean_squared_jerk(y))
    assert f"jerk ratio q/d = {jerk:.3g}" in title
    assert f"KL(q‖d) = {float(q.kl(d)):.4g} nats" in title
    # only the demonstrations: the jerk ratio is over them, no KL without both Gaussians
    fig = plot_samples(x, None, demos=demos)
    jerk = float(mean_squared_jerk(x) / mean_squared_jerk(demos))
    assert f"jerk ratio q/demos = {jerk:.3g}" in fig.texts[0].get_text()
    assert "KL" not in fig.texts[0].get_text()


@pytest.mark.parametrize("D", [1, 4])
def test_samples_beside_the_demos_over_time_for_other_dofs(D):  # noqa: N803
    demos, result = problem(D)
    g = torch.Generator().manual_seed(0)
    x, y = result.final.sample(5, g), result.demos.sample(6, g)
    fig = plot_samples(
        x, demos=demos.positions, demo_samples=y, dist=result.final, demo_dist=result.demos
    )
    assert len(fig.axes) == D
    assert len(fig.axes[0].lines) == 6 + 4 + 5  # same axes: d's samples, demos, q's samples
    assert "KL(q‖d) = 0 nats" in fig.texts[0].get_text()  # q = d in this problem


def test_make_figures_samples_figure_shows_the_demos_and_the_comparison():
    demos, result = problem(2)
    samples = result.final.sample(7, torch.Generator().manual_seed(1))
    y = result.demos.sample(9, torch.Generator().manual_seed(2))
    fig = make_figures(demos, result, None, samples, demo_samples=y)["samples"]
    assert len(fig.axes) == 2
    assert len(fig.axes[0].lines) == 9 + 4 + 1
    assert "9 samples of d" in fig.axes[0].get_title()
    assert fig.axes[1].get_xlabel() == "x [mm]"
    assert "jerk ratio q/d" in fig.texts[0].get_text()
    # old call: default samples of d, as many as the samples of q
    fig = make_figures(demos, result, None, samples)["samples"]
    assert "7 samples of d" in fig.axes[0].get_title()


# ------------------------------------------------- figures a roboticist reads at a glance
def _pick_scene():
    table = {"kind": "box", "center": [0.0, 0.25, -0.02], "size": [0.9, 0.8, 0.04]}
    block = {"kind": "box", "center": [0.0, 0.25, 0.15], "size": [0.1, 0.1, 0.3]}
    return Scene.from_config([table, block], dim=3, safety_radius=0.05)


def test_top_view_leaves_out_the_table_under_every_path():
    """The x-y view of a pick-and-place motion draws the block it passes around, not the
    table top it passes over (which would sit under every line)."""
    scene = _pick_scene()
    t = torch.linspace(0, 1, T, dtype=torch.float64)
    path = torch.stack([0.2 * t, 0.5 * t, 0.1 + 0.3 * torch.sin(torch.pi * t)], -1)  # (T, 3)
    fig = Figure()
    ax = fig.subplots()
    from torch_demoopt.viz import draw_obstacles

    assert draw_obstacles(ax, scene, z_range=(0.1, 0.4)) == [0]  # the table, index 0
    assert len([p for p in ax.patches if p.get_label() == "obstacle"]) == 1
    low = draw_obstacles(fig.subplots(), scene, z_range=(0.02, 0.4))  # within its margin
    assert low == []
    demos = Demonstrations(path[None].repeat(3, 1, 1), units="m")
    fig = plot_samples(path[None], scene, demos=demos.positions, units="m")
    ax = fig.axes[-1]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert any("table top" in t.get_text() for a in fig.axes for t in a.texts)


def test_views_name_what_is_drawn_with_units_and_a_3d_panel():
    from torch_demoopt.viz.figures import plot_views

    sdf = _pick_scene().grid_sdf(
        torch.tensor([-0.5, -0.2, -0.1]), torch.tensor([0.5, 0.7, 0.6]), 24
    )
    x = torch.rand(5, T, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    fig = plot_views({"ProMP conditioned on box 4": x}, sdf, x[:2], {"box_4": x[0, -1]}, x[0], "m")
    front, top, view = fig.axes
    assert (front.get_xlabel(), front.get_ylabel()) == ("x [m]", "z [m]")
    assert view.name == "3d" and view.get_zlabel() == "z [m]"
    labels = [t.get_text() for t in top.get_legend().get_texts()]
    assert "ProMP conditioned on box 4 (5 samples)" in labels
    assert any(t.get_text() == "box 4" for t in top.texts)  # the goal is named
    assert "ProMP conditioned on box 4" in fig.get_suptitle()


def test_curves_name_the_tags_and_draw_the_results_kl():
    _, result = problem(2)
    fig = plot_curves(result.history, final_kl=0.75, units="mm")
    reward, kl, cost = fig.axes
    assert reward.get_ylabel() == "mean reward of the rollouts"
    assert kl.get_ylabel() == "KL(q_i ‖ d) [nats]" and cost.get_ylabel().endswith("[mm × steps]")
    (line,) = [ln for ln in kl.get_lines() if "kl_to_demos" in ln.get_label()]
    assert float(line.get_ydata()[0]) == 0.75
    assert fig.get_suptitle()


def test_dofs_draw_the_demo_mean_on_top_of_the_initial_policy():
    """The initial policy starts at the demos' mean: its mean line would hide the demos'."""
    _, result = problem(2)
    fig = plot_dofs(result.final, result.demos, result.initial, ["x", "y"], "mm")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "demos mean" in labels and "initial (mean = demos') mean" not in labels
    demo_line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "demos mean")
    assert demo_line.get_zorder() >= max(ln.get_zorder() for ln in fig.axes[0].get_lines())


def test_arm_gif_has_one_frame_per_step_and_the_arm_moves(tmp_path):
    """save_gif draws the static figure once and the arm over it per frame
    (`viz.animation.Frames`): the frames are the animation's, at the asked dpi."""
    import numpy as np
    from PIL import Image

    from torch_demoopt.viz.animation import animate_arm, save_gif

    t = torch.linspace(0, 1, 6, dtype=torch.float64)
    base = torch.zeros(6, 2, dtype=torch.float64)
    elbow = torch.stack([torch.cos(t), torch.sin(t)], -1)
    tip = elbow + torch.stack([torch.cos(2 * t), torch.sin(2 * t)], -1)
    links = torch.stack([base, elbow, tip], 1)  # (T=6, L=3, 2)
    anim = animate_arm(links, title="arm", units="m")
    path = save_gif(anim, tmp_path / "arm.gif", dpi=50)
    im = Image.open(path)
    assert im.n_frames == 6
    w, h = anim.frames_spec.figure.get_size_inches() * 50
    assert im.size == (round(w), round(h))
    frames = []
    for k in (0, 5):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    assert np.abs(frames[0] - frames[1]).sum() > 0  # the arm moved between the frames
