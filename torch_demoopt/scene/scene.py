"""A scene: the obstacles of one task, their safety radius and their distance fields.

It supplies d_dist and epsilon_dist of the obstacle reward (seed eq. 3.2): the exact
distance to the union of obstacles (`analytic_sdf`) and the precomputed distance field the
seed reads it from (`grid_sdf`), sized around the demonstrations with `bounds_around`.

Coordinates are world units ordered (x, y[, z]); points have shape (..., dim).

An empty obstacle list is allowed: every distance is then `FAR_DISTANCE` (1e6, finite so
nothing turns into NaN), and the obstacle reward is exactly zero.
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Mapping, Sequence

import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene.grid_sdf import GridSDF, _per_axis, _resolution
from torch_demoopt.scene.primitives import Box, Primitive, Sphere, primitive_from_dict, union_sdf

__all__ = ["Scene", "place_on_demo_mean"]

log = logging.getLogger(__name__)


class Scene:
    """Obstacles in a 2-D or 3-D workspace.

    Args:
        obstacles: primitives (`Sphere`/`Circle`, `Box`), each of dimension `dim`.
        dim: spatial dimension, 2 or 3.
        safety_radius: epsilon_dist of eq. 3.2 [world units], > 0: the margin around the
            obstacles the motion should not enter.

    Grids built by `grid_sdf` are cached per (lower, upper, resolution, dtype, device); the
    obstacles are frozen dataclasses held in a tuple, so a cached grid cannot go stale.
    """

    def __init__(self, obstacles: Sequence[Primitive], dim: int, safety_radius: float):
        if isinstance(dim, bool) or not isinstance(dim, int) or dim not in (2, 3):
            raise UserInputError(f"scene dim must be 2 or 3, got {dim!r}.")
        if (
            isinstance(safety_radius, bool)
            or not isinstance(safety_radius, numbers.Real)
            or not math.isfinite(safety_radius)
            or safety_radius <= 0
        ):
            raise UserInputError(
                f"scene safety_radius must be a positive finite number [world units], got "
                f"{safety_radius!r}."
            )
        obstacles = tuple(obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, (Sphere, Box)):
                raise UserInputError(
                    f"obstacle {i} is a {type(ob).__name__}, not a Sphere/Circle or Box; build "
                    "it with primitive_from_dict or use Scene.from_config."
                )
            if ob.dim != dim:
                raise UserInputError(f"obstacle {i} is {ob.dim}-D but the scene is {dim}-D.")
        self.obstacles: tuple[Primitive, ...] = obstacles
        self.dim = dim
        self.safety_radius = float(safety_radius)
        self._grids: dict[tuple, GridSDF] = {}

    @classmethod
    def from_config(cls, obstacles: Sequence[Mapping], dim: int, safety_radius: float) -> Scene:
        """Scene from config entries such as ``{kind: circle, center: [-20, 5], radius: 3}``.

        See `primitive_from_dict` for the accepted entries; errors name the obstacle index.
        """
        if obstacles is None:
            obstacles = []
        if isinstance(obstacles, (str, bytes, Mapping)) or not isinstance(obstacles, Sequence):
            raise UserInputError(
                f"scene obstacles must be a list of obstacle entries, got {obstacles!r}."
            )
        if isinstance(dim, bool) or not isinstance(dim, int) or dim not in (2, 3):
            raise UserInputError(f"scene dim must be 2 or 3, got {dim!r}.")
        prims = [primitive_from_dict(d, dim, index=i) for i, d in enumerate(obstacles)]
        return cls(prims, dim, safety_radius)

    def __repr__(self) -> str:
        return (
            f"Scene(dim={self.dim}, safety_radius={self.safety_radius}, "
            f"obstacles={list(self.obstacles)})"
        )

    @property
    def is_empty(self) -> bool:
        return len(self.obstacles) == 0

    def analytic_sdf(self, points: torch.Tensor) -> torch.Tensor:
        """Exact signed distance to the union of obstacles.

        Args:
            points: (..., dim) query points [world units].

        Returns:
            (...) signed distance [world units]; `FAR_DISTANCE` everywhere if empty.
        """
        self._check_points(points)
        return union_sdf(self.obstacles, points)

    def bounds_around(
        self, points: torch.Tensor, margin: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Axis-aligned box covering `points` and every obstacle, grown by `margin`.

        Used to size the distance grid around the demonstrations automatically.

        Args:
            points: (..., dim) points to cover [world units], e.g. demos (K, T, dim).
            margin: added on every side [world units], >= 0.

        Returns:
            lower, upper: (dim,) [world units], (x, y[, z]), in points' dtype and device.
        """
        self._check_points(points)
        if (
            isinstance(margin, bool)
            or not isinstance(margin, numbers.Real)
            or not math.isfinite(margin)
            or margin < 0
        ):
            raise UserInputError(f"bounds margin must be a finite number >= 0, got {margin!r}.")
        p = points.detach().reshape(-1, self.dim)
        if not bool(torch.isfinite(p).all()):
            raise UserInputError(
                "points passed to bounds_around contain NaN or inf; clean the demonstrations."
            )
        lows = [p.amin(dim=0)] if p.shape[0] else []
        highs = [p.amax(dim=0)] if p.shape[0] else []
        for ob in self.obstacles:
            lo, hi = ob.bounds()
            lows.append(torch.tensor(lo, dtype=p.dtype, device=p.device))
            highs.append(torch.tensor(hi, dtype=p.dtype, device=p.device))
        if not lows:
            raise UserInputError("bounds_around needs at least one point or one obstacle to cover.")
        lower = torch.stack(lows).amin(dim=0) - margin
        upper = torch.stack(highs).amax(dim=0) + margin
        return lower, upper

    def grid_sdf(
        self,
        lower,
        upper,
        resolution: int | Sequence[int],
        dtype: torch.dtype = torch.float64,
        device=None,
    ) -> GridSDF:
        """Distance grid over [lower, upper] (cached).

        Args:
            lower: (dim,) lower corner [world units], (x, y[, z]).
            upper: (dim,) upper corner [world units], (x, y[, z]).
            resolution: grid points per axis, an int or (dim,) ints ordered (x, y[, z]).
            dtype: storage dtype of the grid values.
            device: device of the grid values.

        Returns:
            GridSDF of the obstacle union; all values `FAR_DISTANCE` for an empty scene.
            Warns if an obstacle pokes out of the box (`GridSDF.from_primitives`), since
            distances outside the grid are extrapolated assuming the obstacles lie inside it.
        """
        lo = _per_axis(lower, self.dim, "grid lower bound")
        hi = _per_axis(upper, self.dim, "grid upper bound")
        res = _resolution(resolution, self.dim)
        key = (lo, hi, res, dtype, torch.device(device) if device is not None else None)
        grid = self._grids.get(key)
        if grid is None:
            grid = GridSDF.from_primitives(self.obstacles, lo, hi, res, dtype=dtype, device=device)
            self._grids[key] = grid
        return grid

    def _check_points(self, points: torch.Tensor) -> None:
        if points.shape[-1] != self.dim:
            raise ValueError(
                f"points have {points.shape[-1]} coordinates in their last axis but the scene "
                f"is {self.dim}-D."
            )


def check_start_and_goal(sdf, trajectories: torch.Tensor, units: str = "") -> None:
    """Refuse a scene whose obstacles cover where the demonstrations start or end.

    A movement that has to begin or finish inside an obstacle cannot be made collision-free
    by any deformation, so this is the user's input to fix, not the optimiser's problem.

    Args:
        sdf: callable (..., dim) -> (...) signed distance (negative inside).
        trajectories: (K, T, dim) demonstrations in the scene's frame.
    """
    ends = torch.stack([trajectories[:, 0], trajectories[:, -1]], 1)  # (K, 2, dim)
    dist = sdf(ends)
    if bool((dist > 0).all()):
        return
    k, e = (int(v) for v in torch.nonzero(dist <= 0)[0])
    where = "start" if e == 0 else "end"
    point = [round(float(v), 4) for v in ends[k, e]]
    raise UserInputError(
        f"an obstacle covers the {where} of demonstration {k} at {point} {units}".rstrip()
        + f" (distance {float(dist[k, e]):.3g}); a movement cannot {where} inside an obstacle:"
        " move or shrink that obstacle (scene.obstacles)."
    )


def place_on_demo_mean(obstacles: Sequence, mean: torch.Tensor) -> list:
    """Obstacle entries whose centre is given as a point of the demo mean.

    An entry ``{kind: circle, center: null, on_demo_mean: s, radius: r}`` gets the demo
    mean at phase s in [0, 1] (time step s (T - 1), linearly interpolated) as its centre,
    so a default obstacle follows whichever demonstrations are loaded (the standard letter
    scene: s = 0.375, step 15 of 41). An explicit centre wins: ``center: [x, y]`` with
    ``on_demo_mean`` keeps the centre (a config that overrides ``scene.obstacles.0.center``
    moves the default obstacle). Entries without ``on_demo_mean`` pass unchanged.

    Args:
        obstacles: config entries (mappings), as for `Scene.from_config`.
        mean: (T, dim) the demo mean [world units].

    Returns:
        The entries, each a plain dict without ``on_demo_mean``.
    """
    T = mean.shape[0]  # noqa: N806
    out = []
    for i, entry in enumerate(obstacles if obstacles is not None else []):
        if not isinstance(entry, Mapping) or "on_demo_mean" not in entry:
            out.append(entry)
            continue
        e = dict(entry)
        phase = e.pop("on_demo_mean")
        if e.get("center") is None:
            ok = isinstance(phase, numbers.Real) and not isinstance(phase, bool)
            if not ok or not (0.0 <= float(phase) <= 1.0):
                raise UserInputError(
                    f"obstacle {i}: on_demo_mean must be a phase in [0, 1] (the point of "
                    f"the demo mean the obstacle sits on), got {phase!r}."
                )
            t = float(phase) * (T - 1)
            lo = min(int(math.floor(t)), T - 1)
            hi = min(lo + 1, T - 1)
            w = t - lo
            centre = (1.0 - w) * mean[lo] + w * mean[hi]
            e["center"] = [float(v) for v in centre]
            log.info(
                "obstacle %d on the demo mean at phase %s: center %s",
                i,
                phase,
                [round(c, 3) for c in e["center"]],
            )
        out.append(e)
    return out
