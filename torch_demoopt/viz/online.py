"""Figures of the online loop (tasks/online.py): the moving-obstacle demo over time.

`plot_online` draws, per update, the wall time against the budget, the collision-free
rate of the served ProMP against the 0.99 bar (updates below it marked), and the distance
of the served distribution from the demonstrations. `animate_online` is the GIF: front
(x-z) and top (x-y) views with the demonstrations (red), the moving obstacle and the
static boxes (grey; the moving one with its safety margin dashed), samples (green) and the
mean (dark green) of the served ProMP at every update.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from torch import Tensor

from torch_demoopt.viz.animation import Frames, freeze_layout
from torch_demoopt.viz.figures import _figure, _np

__all__ = ["animate_online", "plot_online"]

_VIEWS = (("front (x-z)", 0, 2), ("top (x-y)", 0, 1))
_AXES = "xyz"


def plot_online(rows: Sequence[Mapping], budget: float, bar: float = 0.99) -> Figure:
    """Per-update figures of the demo.

    Args:
        rows: one mapping per update with keys ``time`` [s], ``seconds`` [s],
            ``collision_free_rate``, ``kl_to_demos`` [nats], ``max_deviation`` [m].
        budget: seconds per update [s]; bar: the collision-free rate asked for.
    """
    import numpy as np

    t = np.array([r["time"] for r in rows])
    ms = 1e3 * np.array([r["seconds"] for r in rows])
    cf = np.array([r["collision_free_rate"] for r in rows])
    dev = np.array([r["max_deviation"] for r in rows])
    kl = np.array([r["kl_to_demos"] for r in rows])
    fig, axes = _figure(3, 1, size=(7.0, 8.0))
    a0, a1, a2 = axes[:, 0]
    a0.plot(t, ms, "o-", ms=3, label="update")
    a0.axhline(1e3 * budget, color="tab:red", ls="--", label=f"budget {1e3 * budget:.0f} ms")
    a0.set_ylabel("wall time [ms]")
    a0.set_ylim(0, max(1.2e3 * budget, float(ms.max()) * 1.1))
    a0.legend(loc="lower right")
    a1.plot(t, cf, "o-", ms=3, color="tab:green", label="served ProMP")
    low = cf < bar
    if low.any():
        a1.plot(t[low], cf[low], "x", color="tab:red", ms=8, label=f"below {bar}")
    a1.axhline(bar, color="tab:red", ls="--")
    a1.set_ylabel("collision-free rate")
    a1.set_ylim(min(0.9, float(cf.min()) - 0.01), 1.002)
    a1.legend(loc="lower right")
    a2.plot(t, dev, "o-", ms=3, color="tab:purple", label="max |mean - demo mean| [m]")
    a2.set_ylabel("deviation [m]")
    a2.set_xlabel("simulated time [s]")
    a3 = a2.twinx()
    a3.plot(t, kl, color="tab:gray", lw=1, label="KL to demos [nats]")
    a3.set_ylabel("KL to demos [nats]")
    a2.legend(loc="upper left")
    a3.legend(loc="upper right")
    fig.suptitle("online re-optimisation while the obstacle moves")
    return fig


def animate_online(
    frames: Sequence[Mapping],
    demos: Tensor,
    static: Sequence[Mapping] = (),
    safety_radius: float = 0.0,
    fps: float = 10.0,
) -> FuncAnimation:
    """The served ProMP at every update of the demo.

    Args:
        frames: per update a mapping with ``center`` (3,) and ``radius`` of the moving
            sphere [m], ``mean`` (T, 3) and ``samples`` (n, T, 3) of the served ProMP [m],
            and ``title`` (str).
        demos: (K, T, 3) demonstrations [m].
        static: obstacle dicts of the fixed scene (boxes are drawn; the table is skipped).
        safety_radius: drawn around the moving obstacle [m].
        fps: frames per second.
    """
    import numpy as np

    dm = _np(demos)
    pts = [dm.reshape(-1, 3)] + [_np(f["samples"]).reshape(-1, 3) for f in frames]
    allp = np.concatenate(pts, 0)
    lo, hi = allp.min(0), allp.max(0)
    pad = 0.08 * float((hi - lo).max())
    lo, hi = lo - pad, hi + pad
    fig, axes = _figure(1, 2, size=(11.0, 3.6))
    dyn = []
    for (name, h, v), ax in zip(_VIEWS, axes[0], strict=True):
        for o in static:
            if o.get("kind") != "box" or float(o["center"][2]) < 0:  # skip the table top
                continue
            c, s = np.array(o["center"], float), np.array(o["size"], float)
            ax.add_patch(
                Rectangle((c[h] - s[h] / 2, c[v] - s[v] / 2), s[h], s[v], color="0.6", alpha=0.6)
            )
        for k in range(dm.shape[0]):
            ax.plot(dm[k, :, h], dm[k, :, v], color="tab:red", lw=0.6, alpha=0.6)
        body = Circle((0, 0), 0.0, color="0.35", alpha=0.8)
        margin = Circle((0, 0), 0.0, fill=False, ls="--", color="0.35")
        ax.add_patch(body)
        ax.add_patch(margin)
        lines = [ax.plot([], [], color="tab:green", lw=0.5, alpha=0.4)[0] for _ in range(20)]
        (mean_line,) = ax.plot([], [], color="darkgreen", lw=2.0)
        ax.set_xlim(lo[h], hi[h])
        ax.set_ylim(lo[v], hi[v])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{_AXES[h]} [m]")
        ax.set_ylabel(f"{_AXES[v]} [m]")
        ax.set_title(name)
        dyn.append((h, v, body, margin, lines, mean_line))
    title = fig.suptitle("")

    def draw(i: int):
        f = frames[i]
        c = _np(f["center"])
        r = float(f["radius"])
        x = _np(f["samples"])
        m = _np(f["mean"])
        out = [title]
        for h, v, body, margin, lines, mean_line in dyn:
            body.center = (c[h], c[v])
            body.set_radius(r)
            margin.center = (c[h], c[v])
            margin.set_radius(r + safety_radius)
            for j, line in enumerate(lines):
                if j < x.shape[0]:
                    line.set_data(x[j, :, h], x[j, :, v])
            mean_line.set_data(m[:, h], m[:, v])
            out += [body, margin, *lines, mean_line]
        title.set_text(f["title"])
        return out

    freeze_layout(fig)
    anim = FuncAnimation(fig, draw, frames=len(frames), interval=1000.0 / fps, blit=False)
    anim.frames_spec = Frames(fig, draw, len(frames))  # what save_gif draws quickly
    return anim
