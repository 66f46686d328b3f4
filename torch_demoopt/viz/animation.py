"""Animations of the arm following a trajectory (GIF), like the seed's Figs. 3.18 and 3.23.

`animate_arm` draws the robot as a stick figure through its link frame origins, one frame
per time step, with the end-effector trace so far, the demonstrations and the obstacles:

- 2-D (the planar letter arm): one view in the plane, obstacles as drawn by
  `viz.figures.draw_obstacles` (circles/boxes with their safety margin);
- 3-D (the KUKA arm): three orthographic views, front (x-z), top (x-y) and side (y-z), with
  the obstacles read from the grid distance field (the silhouette of its occupied
  vertices along the view axis; from the top shaded by their height), so primitive, mesh
  and point-cloud scenes look alike.

`save_gif` writes an animation as GIF with Pillow (it comes with matplotlib), redrawing
only what changes per frame (`Frames`), atomically: to a temporary ``.gif`` next to the
target, then renamed.
Everything is built on `matplotlib.figure.Figure` (Agg canvas, no pyplot state).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from matplotlib.animation import FuncAnimation, PillowWriter
from torch import Tensor

from torch_demoopt.viz.figures import _figure, _np, _occupancy, draw_obstacles

__all__ = ["animate_arm", "save_gif"]

# (name, horizontal axis, vertical axis, axis projected away) of the 3-D views
_VIEWS = (("front (x-z)", 0, 2, 1), ("top (x-y)", 0, 1, 2), ("side (y-z)", 1, 2, 0))
_AXES = "xyz"


def _obstacles_3d(ax, sdf, h: int, v: int, drop: int) -> None:
    """Occupied vertices (sdf <= 0) of a 3-D GridSDF seen along world axis `drop`: the
    silhouette from the side, shaded by the height of the highest one from the top (as
    in `viz.figures.plot_views`)."""
    import numpy as np

    occ, axes = _occupancy(sdf)  # occ (Z, Y, X): numpy axis of world axis a is 2 - a
    if drop == 2:  # top view: grey level = height of the highest occupied vertex
        has = occ.any(axis=0)  # (Y, X)
        zs = axes[2]
        img = np.where(has, zs[(occ.shape[0] - 1) - np.argmax(occ[::-1], axis=0)], np.nan)
        lo = float(np.nanmin(img)) if has.any() else 0.0
        hi = float(np.nanmax(img)) if has.any() else 1.0
        vmin, vmax = lo, lo + 1.6 * (hi - lo) + 1e-9
    else:
        img = occ.any(axis=2 - drop).astype(float)  # over the remaining axes, z first
        vmin, vmax = 0.0, 2.5
    remaining = [a for a in (2, 1, 0) if a != drop]  # world axes of img's rows, columns
    if remaining.index(h) < remaining.index(v):  # img is (h, v): make it (v, h)
        img = img.T
    ax.imshow(
        img,
        origin="lower",
        extent=(axes[h][0], axes[h][-1], axes[v][0], axes[v][-1]),
        cmap="Greys",
        vmin=vmin,
        vmax=vmax,
        aspect="auto",
        interpolation="nearest",
    )


def animate_arm(
    links: Tensor,
    scene=None,
    sdf=None,
    demos: Tensor | None = None,
    path: Tensor | None = None,
    title: str = "",
    fps: float = 8.0,
    limits: tuple[Tensor, Tensor] | None = None,
    marks: dict[str, Tensor] | None = None,
    units: str = "",
) -> FuncAnimation:
    """The arm moving through T configurations.

    Args:
        links: (T, L, dim) world positions of the link frame origins, base first and the
            end effector last [world units], dim 2 or 3.
        scene: optional `Scene` (2-D: its primitives are drawn).
        sdf: optional 3-D `GridSDF` (3-D: its occupied vertices are drawn).
        demos: optional (K, T', dim) demonstrations, thin red lines.
        path: optional (T, dim) end-effector path to trace; default ``links[:, -1]``.
        title: figure title; the time step is appended.
        fps: frames per second (used for the interval; `save_gif` takes its own).
        limits: optional (lower (dim,), upper (dim,)) of the drawn region; default the
            arm, the path and the demos with a 5 % margin.
        marks: optional {label: (dim,) point [world units]} drawn as labelled markers,
            e.g. the grasp and the drop.
        units: unit of the positions, in the axis labels.

    Returns:
        the `FuncAnimation` (one frame per time step); write it with `save_gif`.
    """
    import numpy as np

    x = _np(links)
    T, L, dim = x.shape  # noqa: N806
    if dim not in (2, 3):
        raise ValueError(f"animate_arm needs 2-D or 3-D link positions, got dim={dim}")
    trace = _np(path) if path is not None else x[:, -1]
    pts = [x.reshape(-1, dim), trace]
    dm = None
    if demos is not None:
        dm = _np(demos)
        pts.append(dm.reshape(-1, dim))
    mk = {k: _np(v).reshape(dim) for k, v in (marks or {}).items()}
    pts += [v[None] for v in mk.values()]
    allp = np.concatenate(pts, 0)
    if limits is None:
        lo, hi = allp.min(0), allp.max(0)
        pad = 0.05 * float((hi - lo).max()) + 1e-9
        lo, hi = lo - pad, hi + pad
    else:
        lo, hi = _np(limits[0]), _np(limits[1])

    views = [("", 0, 1, None)] if dim == 2 else list(_VIEWS)
    fig, axes = _figure(1, len(views), size=(5.2 * len(views), 4.8))
    artists = []
    for (name, h, v, drop), ax in zip(views, axes[0], strict=True):
        if dim == 2:
            draw_obstacles(ax, scene)
        elif sdf is not None and getattr(sdf, "dim", 0) == 3:
            _obstacles_3d(ax, sdf, h, v, drop)
        if dm is not None:
            for k in range(dm.shape[0]):
                ax.plot(
                    dm[k, :, h],
                    dm[k, :, v],
                    color="tab:red",
                    lw=0.6,
                    alpha=0.5,
                    label="demos" if k == 0 else None,
                )
        (arm,) = ax.plot([], [], "-o", color="tab:blue", lw=2.5, ms=4, mfc="navy", label="arm")
        (tr,) = ax.plot([], [], color="tab:green", lw=1.5, label="end effector")
        ax.plot(x[0, 0, h], x[0, 0, v], "ks", ms=7)  # the base
        for (label, p), style in zip(mk.items(), ("*", "X", "P", "D"), strict=False):
            ax.plot(p[h], p[v], style, color="tab:orange", ms=11, mec="k", label=label)
        ax.set_xlim(lo[h], hi[h])
        ax.set_ylim(lo[v], hi[v])
        u = f" [{units}]" if units else ""
        ax.set_xlabel(f"{_AXES[h]}{u}")
        ax.set_ylabel(f"{_AXES[v]}{u}")
        ax.set_aspect("equal", adjustable="box")
        if dim == 3:
            ax.set_title(name)
        artists.append((arm, tr, h, v))
    axes[0, -1].legend(fontsize="x-small", loc="upper right")
    head = fig.suptitle(title)

    def draw(t: int):
        out = []
        for arm, tr, h, v in artists:
            arm.set_data(x[t, :, h], x[t, :, v])
            tr.set_data(trace[: t + 1, h], trace[: t + 1, v])
            out += [arm, tr]
        head.set_text(f"{title}  t = {t}/{T - 1}".strip())
        return [*out, head]

    freeze_layout(fig)
    anim = FuncAnimation(fig, draw, frames=T, interval=1000.0 / fps, blit=False)
    anim.frames_spec = Frames(fig, draw, T)  # what save_gif draws quickly
    return anim


@dataclass
class Frames:
    """An animation `save_gif` can write by redrawing only what changes.

    Attributes:
        figure: the figure, laid out (`freeze_layout`).
        update: frame index -> the artists it changed (everything else is static).
        count: number of frames.
    """

    figure: Any
    update: Callable[[int], list]
    count: int


def _blitted_frames(spec: Frames, dpi: int) -> list:
    """The frames as PIL images: the static figure drawn once, each frame's changed artists
    drawn over a copy of it."""
    from PIL import Image

    fig, canvas = spec.figure, spec.figure.canvas
    old = fig.dpi
    fig.set_dpi(dpi)
    try:
        changed = spec.update(0)
        for a in changed:
            a.set_visible(False)
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for a in changed:
            a.set_visible(True)
        w, h = canvas.get_width_height(physical=True)
        frames = []
        for t in range(spec.count):
            canvas.restore_region(background)
            for a in spec.update(t):
                (a.axes or fig).draw_artist(a)
            rgba = bytes(canvas.buffer_rgba())
            frames.append(Image.frombuffer("RGBA", (w, h), rgba, "raw", "RGBA", 0, 1))
    finally:
        fig.set_dpi(old)
    return frames


def freeze_layout(fig) -> None:
    """Lay the figure out once (constrained layout) and keep those positions for every
    frame: re-running the layout each frame was most of a GIF's cost (the KUKA's two arm
    GIFs took 19 s each, 15 frames of three panels)."""
    fig.canvas.draw()
    fig.set_layout_engine("none")


def save_gif(anim: FuncAnimation, path: str | os.PathLike, fps: float = 8.0, dpi: int = 80) -> Path:
    """Write an animation as GIF, atomically: by redrawing only what changes per frame when
    it carries a `Frames` spec (`animate_arm`, `viz.online.animate_online`), else with
    matplotlib's PillowWriter.

    Args:
        anim: e.g. from `animate_arm`.
        path: target ``.gif`` file.
        fps: frames per second of the GIF.
        dpi: resolution of the frames.

    Returns:
        the path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Pillow picks the format from the suffix, so the temporary file ends in .gif too
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex}.tmp.gif")
    try:
        spec = getattr(anim, "frames_spec", None)
        if spec is None:  # any other animation: matplotlib's own writer
            anim.save(str(tmp), writer=PillowWriter(fps=fps), dpi=dpi)
        else:
            frames = _blitted_frames(spec, dpi)
            frames[0].save(
                tmp, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0
            )
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
