"""Figures of a run (matplotlib, headless); see figures.py."""

from torch_demoopt.viz.figures import (
    FIGURE_NAMES,
    draw_obstacles,
    make_figures,
    plot_curves,
    plot_demos,
    plot_dofs,
    plot_samples,
    render_figures,
    save_figures,
    save_images,
)

__all__ = [
    "FIGURE_NAMES",
    "draw_obstacles",
    "make_figures",
    "plot_curves",
    "plot_demos",
    "plot_dofs",
    "plot_samples",
    "render_figures",
    "save_figures",
    "save_images",
]
