"""Analytic obstacle primitives and their exact signed distance functions.

The obstacle reward of the seed (eq. 3.2) needs d_dist(x), the Euclidean distance from a
point to the closest obstacle. This module gives that distance in closed form for simple
shapes, which is used directly (`Scene.analytic_sdf`) and to fill the precomputed grid the
seed reads distances from (`GridSDF.from_primitives`).

Sign convention: negative inside an obstacle, zero on its surface, positive outside.
Coordinates are world units, ordered (x, y) in 2-D and (x, y, z) in 3-D; `points` have shape
(..., dim) and distances (...). dtype and device follow `points`.

Primitives are frozen dataclasses holding plain floats, so a `Scene` that caches a grid built
from them cannot see them change afterwards.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch

from torch_demoopt.errors import UserInputError

__all__ = [
    "FAR_DISTANCE",
    "Box",
    "Circle",
    "Primitive",
    "Sphere",
    "primitive_from_dict",
    "union_sdf",
]

#: Distance reported where there is no obstacle at all (empty scene). Large but finite, so
#: that rewards are exactly zero and arithmetic never produces inf - inf = NaN; exactly
#: representable in float32.
FAR_DISTANCE = 1.0e6


def _as_float_tuple(value, what: str) -> tuple[float, ...]:
    """A finite 1-D vector as a tuple of floats; `what` names it in the error message."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu()
    if hasattr(value, "tolist"):  # torch / numpy arrays
        value = value.tolist()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise UserInputError(f"{what} must be a list of numbers, got {value!r}.")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise UserInputError(f"{what} must be a list of numbers, got {value!r}.")
        if not math.isfinite(v):
            raise UserInputError(f"{what} must be finite, got {value!r}.")
        out.append(float(v))
    if not out:
        raise UserInputError(f"{what} must not be empty.")
    return tuple(out)


def _as_positive_float(value, what: str) -> float:
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise UserInputError(f"{what} must be a positive number, got {value!r}.")
    if not math.isfinite(value) or value <= 0:
        raise UserInputError(f"{what} must be a positive finite number, got {value!r}.")
    return float(value)


def _vec(values: tuple[float, ...], points: torch.Tensor, what: str) -> torch.Tensor:
    """`values` as a tensor matching `points`, after checking the dimension agrees."""
    if points.shape[-1] != len(values):
        raise ValueError(
            f"points have {points.shape[-1]} coordinates in their last axis but the {what} "
            f"is {len(values)}-D."
        )
    return torch.as_tensor(values, dtype=points.dtype, device=points.device)


@dataclass(frozen=True)
class Sphere:
    """A ball: a circle in 2-D, a sphere in 3-D (any dimension works).

    Args:
        center: (dim,) centre [world units], (x, y[, z]).
        radius: radius [world units], > 0.
    """

    center: tuple[float, ...]
    radius: float

    kind = "sphere"

    def __post_init__(self):
        object.__setattr__(self, "center", _as_float_tuple(self.center, "sphere center"))
        object.__setattr__(self, "radius", _as_positive_float(self.radius, "sphere radius"))

    @property
    def dim(self) -> int:
        return len(self.center)

    def bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Axis-aligned bounding box ((dim,) lower, (dim,) upper) [world units]."""
        return (
            tuple(c - self.radius for c in self.center),
            tuple(c + self.radius for c in self.center),
        )

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        """Exact signed distance.

        Args:
            points: (..., dim) query points [world units].

        Returns:
            (...) signed distance [world units], negative inside.
        """
        c = _vec(self.center, points, "sphere")
        return torch.linalg.vector_norm(points - c, dim=-1) - self.radius


#: 2-D name for the same shape.
Circle = Sphere


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (a rectangle in 2-D).

    The distance is computed in the box's own frame (`_to_local`), so an orientation can be
    added later by rotating the query points there without touching the distance formula.

    Args:
        center: (dim,) centre [world units], (x, y[, z]).
        size: (dim,) full edge lengths [world units], each > 0.
    """

    center: tuple[float, ...]
    size: tuple[float, ...]

    kind = "box"

    def __post_init__(self):
        center = _as_float_tuple(self.center, "box center")
        size = _as_float_tuple(self.size, "box size")
        if len(size) != len(center):
            raise UserInputError(
                f"box size has {len(size)} entries but its center has {len(center)}; give one "
                "edge length per axis."
            )
        if any(s <= 0 for s in size):
            raise UserInputError(f"box size entries must all be > 0, got {list(size)}.")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "size", size)

    @property
    def dim(self) -> int:
        return len(self.center)

    def bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Axis-aligned bounding box ((dim,) lower, (dim,) upper) [world units]."""
        return (
            tuple(c - s / 2 for c, s in zip(self.center, self.size, strict=True)),
            tuple(c + s / 2 for c, s in zip(self.center, self.size, strict=True)),
        )

    def _to_local(self, points: torch.Tensor) -> torch.Tensor:
        """(..., dim) world points -> box frame (origin at the centre, axes along the edges)."""
        return points - _vec(self.center, points, "box")

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        """Exact signed distance, including the Euclidean distance to edges and corners.

        Args:
            points: (..., dim) query points [world units].

        Returns:
            (...) signed distance [world units], negative inside.
        """
        half = _vec(self.size, points, "box") / 2
        q = self._to_local(points).abs() - half  # (..., dim) per-axis excess over the faces
        outside = torch.linalg.vector_norm(q.clamp(min=0), dim=-1)
        inside = q.amax(dim=-1).clamp(max=0)  # distance to the nearest face, <= 0
        return outside + inside


Primitive = Sphere | Box

_KINDS = {"circle": Sphere, "sphere": Sphere, "box": Box}
_KEYS = {Sphere: ("center", "radius"), Box: ("center", "size")}


def primitive_from_dict(d: Mapping, dim: int, index: int | None = None) -> Primitive:
    """Parse one obstacle entry of a scene config.

    Accepted entries (keys are exact, nothing else is allowed)::

        {kind: circle, center: [x, y], radius: r}          # 2-D only
        {kind: sphere, center: [x, y(, z)], radius: r}
        {kind: box, center: [x, y(, z)], size: [sx, sy(, sz)]}   # full edge lengths

    Args:
        d: mapping with the keys above.
        dim: spatial dimension of the scene (2 or 3); center and size must have this length.
        index: position of the entry in the obstacle list, used in error messages.

    Raises:
        UserInputError: unknown kind, missing or unexpected key, wrong dimension, non-finite
            numbers, non-positive radius or size. The message names the obstacle and key.
    """
    where = "obstacle" if index is None else f"obstacle {index}"
    if not isinstance(d, Mapping):
        raise UserInputError(
            f"{where} must be a mapping like {{kind: circle, center: [..], radius: ..}}, got {d!r}."
        )
    if "kind" not in d:
        raise UserInputError(
            f"{where} has no 'kind' key; set kind to one of {sorted(_KINDS)}. Entry: {dict(d)}."
        )
    kind = d["kind"]
    if kind not in _KINDS:
        raise UserInputError(f"{where}: unknown kind {kind!r}; use one of {sorted(_KINDS)}.")
    if kind == "circle" and dim != 2:
        raise UserInputError(
            f"{where}: kind 'circle' is 2-D but the scene is {dim}-D; use kind 'sphere'."
        )
    cls = _KINDS[kind]
    keys = _KEYS[cls]
    missing = [k for k in keys if k not in d]
    if missing:
        raise UserInputError(
            f"{where} (kind {kind}) is missing key(s) {missing}; it needs {list(keys)}."
        )
    extra = sorted(str(k) for k in d if k != "kind" and k not in keys)
    if extra:
        raise UserInputError(
            f"{where} (kind {kind}) has unexpected key(s) {extra}; allowed are {list(keys)}."
        )

    center = _as_float_tuple(d["center"], f"{where}: 'center'")
    if len(center) != dim:
        raise UserInputError(
            f"{where}: 'center' has {len(center)} coordinates but the scene is {dim}-D."
        )
    if cls is Sphere:
        radius = _as_positive_float(d["radius"], f"{where}: 'radius'")
        return Sphere(center=center, radius=radius)
    size = _as_float_tuple(d["size"], f"{where}: 'size'")
    if len(size) != dim:
        raise UserInputError(
            f"{where}: 'size' has {len(size)} entries but the scene is {dim}-D; give one full "
            "edge length per axis."
        )
    if any(s <= 0 for s in size):
        raise UserInputError(f"{where}: 'size' entries must all be > 0, got {list(size)}.")
    return Box(center=center, size=size)


def union_sdf(primitives: Sequence[Primitive], points: torch.Tensor) -> torch.Tensor:
    """Signed distance to the union of primitives (minimum over them).

    Args:
        primitives: obstacles, all of dimension `points.shape[-1]`.
        points: (..., dim) query points [world units].

    Returns:
        (...) signed distance [world units]. With no primitives every entry is
        `FAR_DISTANCE` (a constant, not attached to the autograd graph of `points`).
    """
    if len(primitives) == 0:
        return points.new_full(points.shape[:-1], FAR_DISTANCE)
    d = torch.stack([p.sdf(points) for p in primitives], dim=0)  # (n_obstacles, ...)
    return d.amin(dim=0)
