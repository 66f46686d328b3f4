"""A signed distance field sampled on a regular grid and read back by interpolation.

The seed reads d_dist(x) in the obstacle reward (eq. 3.2) "from a precomputed distance
field"; this is that field. Values are sampled at the vertices of a regular (possibly
anisotropic) grid and interpolated bilinearly (2-D) or trilinearly (3-D) with
`torch.nn.functional.grid_sample(align_corners=True)`, so the field is differentiable with
respect to the query points.

Axis order, the one thing that is easy to get wrong here:
- `values` is laid out (Y, X) in 2-D and (Z, Y, X) in 3-D (row-major image/volume order);
- every per-axis vector (`lower`, `upper`, `spacing`, `resolution`) and every point is
  ordered (x, y[, z]) -- which is also the order grid_sample reads its coordinates in.

Outside the grid box the field is extended as

    d(p) = d_grid(clamp(p, lower, upper)) + ||p - clamp(p, lower, upper)||,

i.e. the value at the nearest point of the box plus the Euclidean distance to the box. It is
continuous across the box faces, keeps growing away from the box, and is finite for every
finite query. Obstacles are assumed to lie inside the grid. Then, with c = clamp(p) and
delta = ||p - c||, the true distance lies in [max(delta, d(c) - delta), d(c) + delta]: the
extension is its upper end, exact when the nearest obstacle point is straight through the
face (along its normal) and otherwise overstating the clearance by at most 2 delta. A query
more than the safety radius outside the box is never penalised, rightly (it is at least
delta from every obstacle); one just outside can be penalised too little. The task builders
size the grid around the demonstrations and the obstacles with a margin (`scene.grid_margin`,
`scene.grid_padding`) so that samples stay inside it.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene.primitives import Primitive, union_sdf

__all__ = ["GridSDF"]

# Grid points evaluated per call of the user's function when filling a grid, so that a large
# 3-D grid never materialises all (n_obstacles, P) distances at once.
_FILL_CHUNK = 1 << 18


def _per_axis(value, dim: int, what: str) -> tuple[float, ...]:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().reshape(-1).tolist()
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = [value] * dim
    if isinstance(value, (str, bytes)):
        raise UserInputError(f"{what} must be a number or {dim} numbers, got {value!r}.")
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise UserInputError(f"{what} must be a number or {dim} numbers, got {value!r}.") from None
    if len(out) != dim:
        raise UserInputError(f"{what} must have {dim} entries (x, y[, z]), got {value!r}.")
    if not all(math.isfinite(v) for v in out):
        raise UserInputError(f"{what} must be finite, got {value!r}.")
    return out


def _resolution(resolution, dim: int) -> tuple[int, ...]:
    if hasattr(resolution, "tolist"):  # torch / numpy
        resolution = resolution.tolist()
    if isinstance(resolution, numbers.Integral) and not isinstance(resolution, bool):
        resolution = [resolution] * dim
    try:
        res = tuple(resolution)
    except TypeError:
        raise UserInputError(
            f"grid resolution (scene.grid_resolution) must be an int or {dim} ints "
            f"(x, y[, z]), got {resolution!r}."
        ) from None
    if len(res) != dim or not all(
        isinstance(r, numbers.Integral) and not isinstance(r, bool) for r in res
    ):
        raise UserInputError(
            f"grid resolution (scene.grid_resolution) must be an int or {dim} ints "
            f"(x, y[, z]), got {resolution!r}."
        )
    if any(r < 2 for r in res):
        raise UserInputError(
            f"grid resolution (scene.grid_resolution) counts grid points per axis and must "
            f"be >= 2, got {list(res)}."
        )
    return tuple(int(r) for r in res)


class GridSDF:
    """Signed distance field on a regular grid, interpolated with `grid_sample`.

    Args:
        values: (Y, X) or (Z, Y, X) signed distances [world units] at the grid vertices; its
            dtype is the storage and interpolation dtype (float32 is fine for big grids).
        lower: (dim,) world position of the first vertex [world units], (x, y[, z]).
        upper: (dim,) world position of the last vertex [world units], (x, y[, z]).

    Calling the field evaluates `points: (..., dim) [world units] -> (...) [world units]`;
    see the module docstring for the behaviour outside [lower, upper].
    """

    def __init__(self, values: torch.Tensor, lower, upper):
        values = torch.as_tensor(values)
        if values.ndim not in (2, 3):
            raise UserInputError(
                f"GridSDF values must be (Y, X) or (Z, Y, X), got shape {tuple(values.shape)}."
            )
        if not values.is_floating_point():
            values = values.to(torch.get_default_dtype())
        if any(n < 2 for n in values.shape):
            raise UserInputError(
                f"GridSDF needs at least 2 grid points per axis, got shape {tuple(values.shape)}."
            )
        if not bool(torch.isfinite(values).all()):
            raise UserInputError(
                "GridSDF values contain NaN or inf; fill them with finite distances."
            )
        dim = values.ndim
        lo = _per_axis(lower, dim, "grid lower bound")
        hi = _per_axis(upper, dim, "grid upper bound")
        if any(h <= l for l, h in zip(lo, hi, strict=True)):
            raise UserInputError(
                f"grid bounds must satisfy lower < upper on every axis, got lower={list(lo)}, "
                f"upper={list(hi)}."
            )
        self.values = values
        self.lower = torch.tensor(lo, dtype=values.dtype, device=values.device)
        self.upper = torch.tensor(hi, dtype=values.dtype, device=values.device)

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        return self.values.ndim

    @property
    def resolution(self) -> tuple[int, ...]:
        """Grid points per axis, ordered (x, y[, z])."""
        return tuple(reversed(self.values.shape))

    @property
    def spacing(self) -> torch.Tensor:
        """(dim,) distance between neighbouring vertices [world units], (x, y[, z])."""
        n = torch.tensor(self.resolution, dtype=self.values.dtype, device=self.values.device)
        return (self.upper - self.lower) / (n - 1)

    @property
    def dtype(self) -> torch.dtype:
        return self.values.dtype

    @property
    def device(self) -> torch.device:
        return self.values.device

    def to(self, dtype: torch.dtype | None = None, device=None) -> GridSDF:
        """A copy of the field with values (and bounds) in `dtype` on `device`."""
        out = GridSDF.__new__(GridSDF)
        out.values = self.values.to(dtype=dtype, device=device)
        out.lower = self.lower.to(dtype=dtype, device=device)
        out.upper = self.upper.to(dtype=dtype, device=device)
        return out

    def __repr__(self) -> str:
        return (
            f"GridSDF(resolution={self.resolution}, lower={self.lower.tolist()}, "
            f"upper={self.upper.tolist()}, dtype={self.dtype})"
        )

    # ------------------------------------------------------------------ evaluation
    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """Interpolated signed distance, differentiable w.r.t. `points`.

        Args:
            points: (..., dim) query points [world units], (x, y[, z]).

        Returns:
            (...) signed distance [world units], in `points.dtype` on `points.device`.
            Interpolation itself runs in the grid's dtype and device.
        """
        if points.shape[-1] != self.dim:
            raise ValueError(
                f"points have {points.shape[-1]} coordinates but the grid is {self.dim}-D."
            )
        batch = points.shape[:-1]
        p = points.reshape(-1, self.dim).to(dtype=self.dtype, device=self.device)  # (P, dim)
        # grid_sample indexes memory from the coordinates: a NaN there can crash the process
        # instead of raising (one sum finds a NaN or inf anywhere; the full test confirms it)
        if not bool(torch.isfinite(p.sum())) and not bool(torch.isfinite(p).all()):
            raise FloatingPointError("GridSDF was asked for the distance of NaN or inf points")
        scale = 2.0 / (self.upper - self.lower)  # (dim,): the box onto [-1, 1]
        u = torch.addcmul(-1.0 - self.lower * scale, p, scale)  # (P, dim), [-1, 1] in the box
        inp = self.values[None, None]  # (1, 1, [Z,] Y, X)
        grid = u.reshape((1,) * self.dim + u.shape)  # (1, [1,] 1, P, dim), last axis (x, y[, z])
        # border padding reads a point beyond the box at its nearest point of the box
        d = F.grid_sample(inp, grid, mode="bilinear", padding_mode="border", align_corners=True)
        d = d.reshape(-1)  # (P,)
        # the distance to the box (zero inside), for all points at once: a whole-arm batch
        # has a third of its points outside (the base), where picking them out first cost
        # twice as much; the norm's gradient at zero is zero
        d = d + torch.linalg.vector_norm((u - u.clamp(-1.0, 1.0)) / scale, dim=-1)
        return d.reshape(batch).to(dtype=points.dtype, device=points.device)

    def gradient(self, points: torch.Tensor) -> torch.Tensor:
        """Spatial gradient of the interpolated field, by autograd through `__call__`.

        The interpolant is piecewise (bi/tri)linear in the cell, so the gradient is piecewise
        smooth and jumps across cell faces (there autograd returns one of the one-sided
        values). Outside the grid it is the gradient of the extension in the module
        docstring. The result is detached: no graph is built through it.

        Args:
            points: (..., dim) query points [world units].

        Returns:
            (..., dim) gradient [world units / world units], in `points.dtype`.
        """
        with torch.enable_grad():
            p = points.detach().requires_grad_(True)
            (g,) = torch.autograd.grad(self(p).sum(), p)
        return g

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_function(
        cls,
        fn: Callable[[torch.Tensor], torch.Tensor],
        lower,
        upper,
        resolution: int | Sequence[int],
        padding: float | Sequence[float] = 0.0,
        dtype: torch.dtype = torch.float64,
        device=None,
    ) -> GridSDF:
        """Sample `fn` at the vertices of a regular grid.

        Args:
            fn: signed distance, (P, dim) points [world units] -> (P,) [world units].
            lower: (dim,) lower corner [world units], (x, y[, z]).
            upper: (dim,) upper corner [world units], (x, y[, z]).
            resolution: grid points per axis (>= 2), one int for all axes or (dim,) ints
                ordered (x, y[, z]); anisotropic grids are fine.
            padding: scalar or (dim,) margin [world units] >= 0 added on both sides of every
                axis before sampling.
            dtype: storage dtype of the values; `fn` is evaluated in this dtype.
            device: device of the values.
        """
        try:
            dim = torch.as_tensor(lower, dtype=torch.float64).numel()
        except (TypeError, ValueError, RuntimeError):
            raise UserInputError(
                f"grid lower bound must be 2 or 3 numbers, got {lower!r}."
            ) from None
        if dim not in (2, 3):
            raise UserInputError(f"GridSDF supports 2-D and 3-D grids, got a {dim}-D bound.")
        lo = _per_axis(lower, dim, "grid lower bound")
        hi = _per_axis(upper, dim, "grid upper bound")
        pad = _per_axis(padding, dim, "grid padding")
        if any(v < 0 for v in pad):
            raise UserInputError(f"grid padding must be >= 0, got {list(pad)}.")
        res = _resolution(resolution, dim)
        lo = tuple(l - p for l, p in zip(lo, pad, strict=True))
        hi = tuple(h + p for h, p in zip(hi, pad, strict=True))
        if any(h <= l for l, h in zip(lo, hi, strict=True)):
            raise UserInputError(
                f"grid bounds must satisfy lower < upper on every axis, got lower={list(lo)}, "
                f"upper={list(hi)}."
            )
        axes = [
            torch.linspace(l, h, n, dtype=dtype, device=device)
            for l, h, n in zip(lo, hi, res, strict=True)
        ]
        # meshgrid in (.., y, x) order gives the (Z, Y, X) layout; stack back to (x, y, z).
        mesh = torch.meshgrid(*reversed(axes), indexing="ij")
        pts = torch.stack(tuple(reversed(mesh)), dim=-1).reshape(-1, dim)  # (P, dim)
        with torch.no_grad():
            vals = torch.cat(
                [
                    torch.as_tensor(fn(chunk), dtype=dtype, device=device).reshape(-1)
                    for chunk in pts.split(_FILL_CHUNK)
                ]
            )
        if vals.numel() != pts.shape[0]:
            raise ValueError(
                f"fn returned {vals.numel()} distances for {pts.shape[0]} points; it must map "
                "(P, dim) points to (P,) distances."
            )
        return cls(vals.reshape(tuple(reversed(res))), lo, hi)

    @classmethod
    def from_primitives(
        cls,
        primitives: Sequence[Primitive],
        lower,
        upper,
        resolution: int | Sequence[int],
        padding: float | Sequence[float] = 0.0,
        dtype: torch.dtype = torch.float64,
        device=None,
    ) -> GridSDF:
        """Grid of the exact union SDF of `primitives` (see `from_function` for arguments).

        With no primitives every value is `FAR_DISTANCE`. Warns when a primitive pokes out of
        the box: outside the grid the field is extrapolated as if every obstacle lay inside
        it (module docstring), so a point inside that part of the obstacle reads as free.
        """
        primitives = tuple(primitives)
        grid = cls.from_function(
            lambda p: union_sdf(primitives, p), lower, upper, resolution, padding, dtype, device
        )
        lo, hi = grid.lower.tolist(), grid.upper.tolist()  # with the padding
        for i, ob in enumerate(primitives):
            olo, ohi = ob.bounds()
            if any(a < b for a, b in zip(olo, lo, strict=True)) or any(
                a > b for a, b in zip(ohi, hi, strict=True)
            ):
                warnings.warn(
                    f"obstacle {i} ({ob}) extends beyond the grid bounds lower={lo}, "
                    f"upper={hi}; outside the grid its distances are wrong (a point inside "
                    "it can read as free). Enlarge the grid (e.g. a bigger margin).",
                    stacklevel=2,
                )
        return grid
