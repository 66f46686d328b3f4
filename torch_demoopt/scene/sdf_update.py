"""Fast updates of a point-cloud distance field for a moving obstacle (issue 7).

The seed builds its distance field once from a Kinect point cloud (section 4.3.1, with
MoveIt's propagation distance field) and names *dynamic obstacles* as future work (chapter 5):
an online loop that re-scans the scene ~10 times a second must bring the field up to date in
a small part of 100 ms. `IncrementalPointCloudSDF` holds the occupancy grid and the field of
`scene.point_cloud` (the same three steps: nearest-vertex occupancy, fill, signed distance;
`GridSDF` layout, values (Z, Y, X), bounds (x, y, z)) and, given the next cloud, recomputes
the distances only where they can have changed.

**Truncation.** The field is a *truncated* signed distance: the values of `point_cloud_sdf`
clamped to [-truncation, +truncation]. For the obstacle reward, eq. 3.2
(`costs.obstacle.ObstacleReward`, which reads d only through max(eps - d, 0)), this changes
nothing in free space and near surfaces:

* *Free side.* If a vertex of a grid cell is above truncation, all of the cell's vertices
  are free (an occupied one would be within a cell diagonal) and, free-space distances being
  1-Lipschitz, >= truncation - diagonal; so the interpolated field of a cell can fall below
  eps only where all its vertices are unclamped, provided

      truncation >= eps + r + cell diagonal        (`required_truncation`).

  Then the two fields give the same rewards *and* reward gradients at every query point
  (both are >= eps where a vertex is clamped; outside the grid box too, the extension adding
  the same distance to the box to both) -- except deep inside obstacles, next item. r = 0
  for a point (the end effector in task space); the whole-arm reward
  (`costs.robot_obstacle`) reads sdf - r_p at sphere centres, so r is the largest collision
  sphere (0.08 m on the KUKA).
* *Inside.* By the same argument for the distance to free space, rewards and gradients agree
  at every query whose distance (read at its nearest point of the grid box) is above
  -(truncation - diagonal). Deeper points get at most the penalty of a truncation-deep
  penetration, weight * (eps + truncation) / eps per step (4.3x the touching cost at the
  defaults), and little or no gradient. In the pick-and-place scenes only vertices inside
  the table slab and the filled columns under the boxes lie deeper than 5 cm
  (`benchmarks/sdf_update.md`: deepest -0.087 m at 64^3), so at 0.1 m the clamp acts in
  free space only.

The default, 0.1 m, covers the task-space reward of every pick-and-place preset (eps = 0.03
m; the cell diagonal is 24 mm at 64^3, 12 mm at 128^3); pass ``truncation=0.15`` for the
KUKA's whole-arm reward (needs 0.122-0.134 m). `check_safety_radius` checks the inequality.
Distances read from the field for anything else (clearance reports) saturate at +-truncation.

**Why the local update is exact.** Let C be the vertices whose occupancy changed (XOR of old
and new grid) and R = truncation + voxel, voxel the smallest spacing. A free vertex's
clamped value is min(d, truncation), d its distance to the nearest occupied vertex; an
occupied vertex's is max(voxel - d', -truncation), d' its distance to the nearest free
vertex, i.e. a function of min(d', R). If dist(v, C) >= R, then min(d, R) and min(d', R) are
unchanged: if the old nearest occupied vertex is closer than R it is not in C, so still
occupied, so the new distance is no larger; symmetrically the old is no larger than the new;
and if both are >= R both clamp to R. So only vertices within R of C can change, all inside
the bounding box of C dilated by K_a = floor(R / spacing_a) vertices per axis (the region S).
Their new values depend only on occupied/free vertices within R, all inside S dilated once
more by K; the distances are computed there by a *windowed* separable transform:

    D(v) = min_dx [ (dx s_x)^2 + min_dy [ (dy s_y)^2 + (dz_nearest(v + dx + dy) s_z)^2 ] ]

over |dy| <= K_y, |dx| <= K_x, where dz_nearest is the exact 1-D distance along the z column
within +-K_z (a forward and a backward scan). The windowed minimum is never below the true squared
distance and equals it whenever that is <= R^2 (a nearer-than-R vertex has every
|d_a| s_a <= R), which is all the clamp looks at. The additions run in the same order as
scipy's `distance_transform_edt` computes its distances ((z^2 + y^2) + x^2 from the nearest
vertex), so in float64 the result equals `point_cloud_sdf` clamped to +-truncation up to
ties between equidistant vertices (<= 1e-16 m; the tests assert 1e-12). A float32 field is
updated in float32 arithmetic (~1.5x faster; equal to float32 rounding, ~1e-8 m). A full
rebuild (always float64) by the same transform runs when S holds more than
`rebuild_fraction` (default 0.5) of the grid; it is also 2-3x faster than `point_cloud_sdf`.

**Measured** (`benchmarks/sdf_update.md`; one thread on a shared 2-core CPU, +-30%): the
pick-and-place grid (1 x 0.9 x 0.66 m), table, five boxes and ball, a 5 cm sphere moving
2 cm per step, 80k-point clouds from the synthetic 640 x 480 camera with a frozen
background. At 64^3 / 96^3 / 128^3, truncation 0.1 m: `point_cloud_sdf` 68 / 221 / 636 ms,
the full truncated rebuild 25 / 83 / 238 ms, an update (occupancy included) 8 / 17 / 38 ms
median (float32 field: 7 / 13 / 27 ms), recomputing ~8% of the grid; the cost grows with
truncation (0.05 / 0.15 m at 128^3: 18 / 77 ms). A per-step `BackgroundScanner.scan` costs
~14 ms, a whole `synthetic_scan` ~200 ms. A fresh *noisy* scan of the whole scene flips
~0.8% of the vertices, all over the table (depth noise ~4 mm at 1.6 m against 5-16 mm
voxels), and so forces a full rebuild every step: an online loop needs a background model
(`BackgroundScanner`) so that only what moved changes.

Memory: the held grid is one (Z, Y, X) tensor in `dtype` plus one bool occupancy grid; an
update allocates a copy of the values (copy on write: a returned `GridSDF` never changes).
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene.depth_camera import DEFAULT_CAMERA, PinholeCamera, cast_rays
from torch_demoopt.scene.grid_sdf import GridSDF
from torch_demoopt.scene.point_cloud import FILLS, _check_points, _grid, occupancy_grid
from torch_demoopt.scene.primitives import Primitive

__all__ = [
    "DEFAULT_TRUNCATION",
    "BackgroundScanner",
    "IncrementalPointCloudSDF",
    "SDFUpdate",
    "required_truncation",
    "truncated_signed_distance",
]

#: Default clamp of the field [world units; metres in the presets], see the module docstring.
DEFAULT_TRUNCATION = 0.1


# ------------------------------------------------------------------------------ checks
def _positive(value, what: str) -> float:
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not (math.isfinite(value) and value > 0)
    ):
        raise UserInputError(f"{what} must be a finite number > 0, got {value!r}.")
    return float(value)


def _points(points, where: str) -> np.ndarray:
    """(P, 3) float64 numpy copy of `points`, or a UserInputError naming `where`."""
    try:
        p = np.asarray(torch.as_tensor(points).detach().cpu())
    except (TypeError, ValueError, RuntimeError) as e:
        raise UserInputError(f"{where}: points must be a (P, 3) array of numbers ({e}).") from None
    return _check_points(p, where)


def required_truncation(
    safety_radius: float, spacing: Sequence[float], sphere_radius: float = 0.0
) -> float:
    """Smallest truncation that leaves eq.-3.2 rewards unchanged: eps + r + cell diagonal.

    Args:
        safety_radius: eps [world units], > 0.
        spacing: (3,) vertex spacing [world units], (x, y, z).
        sphere_radius: r [world units], >= 0: the largest collision sphere whose centre
            reads the field (0 for a point / the end effector in task space).

    Returns:
        the bound [world units] (module docstring, "Truncation").
    """
    eps = _positive(safety_radius, "safety_radius")
    if (
        isinstance(sphere_radius, bool)
        or not (isinstance(sphere_radius, numbers.Real) and math.isfinite(sphere_radius))
        or sphere_radius < 0
    ):
        raise UserInputError(f"sphere_radius must be a finite number >= 0, got {sphere_radius!r}.")
    s = [float(v) for v in spacing]
    return eps + float(sphere_radius) + math.sqrt(sum(v * v for v in s))


# ------------------------------------------------------------------- the windowed transform
def _margins(spacing_zyx: Sequence[float], radius: float) -> tuple[int, int, int]:
    """(Kz, Ky, Kx) = floor(radius / s): the offsets |k| with |k| s <= radius.

    A vertex at exactly `radius` clamps to the same value whether it is counted or not, so
    rounding radius / s down at an exact integer is harmless."""
    return tuple(int(math.floor(radius / s)) for s in spacing_zyx)


def _box_slices(box) -> tuple[slice, slice, slice]:
    return tuple(slice(a, b) for a, b in box)


def _windowed_tsdf(
    occ: np.ndarray,
    spacing_zyx: Sequence[float],
    truncation: float,
    box,
    dtype: torch.dtype = torch.float64,
) -> Tensor:
    """Truncated signed distance of `occ` on the vertices of `box` (module docstring).

    Args:
        occ: (Z, Y, X) bool occupancy of the whole grid.
        spacing_zyx: (3,) spacing [world units] ordered (z, y, x) like the array axes.
        truncation: clamp [world units].
        box: ((z0, z1), (y0, y1), (x0, x1)) half-open vertex ranges of the output.
        dtype: of the arithmetic: float64 (equal to scipy's result up to ties) or float32
            (~1.6x faster, for a float32 field; agrees to float32 rounding).

    Returns:
        (z1 - z0, y1 - y0, x1 - x0) CPU tensor in `dtype`, values in [-truncation, truncation].
    """
    sz, sy, sx = (float(s) for s in spacing_zyx)
    voxel = min(sz, sy, sx)
    kz, ky, kx = _margins((sz, sy, sx), truncation + voxel)
    (z0, z1), (y0, y1), (x0, x1) = box
    nz, ny, nx = occ.shape
    lz, ly, lx = z1 - z0, y1 - y0, x1 - x0
    wt = dtype  # arithmetic dtype of the squared distances
    # context: the z scan runs over +-Kz rows, the y / x windows are +-K (clipped to the grid)
    wz0, wz1 = max(z0 - kz, 0), min(z1 + kz, nz)
    wy0, wy1 = max(y0 - ky, 0), min(y1 + ky, ny)
    wx0, wx1 = max(x0 - kx, 0), min(x1 + kx, nx)
    occ_t = torch.from_numpy(occ)
    win = occ_t[wz0:wz1, wy0:wy1, wx0:wx1]
    targets = torch.stack([win, ~win], dim=1)  # (z, 2, y, x): nearest occupied / free vertex
    # 1-D pass along z: index of the last and next target in the column, one (2, y, x) slice
    # at a time (a cumulative max over the 4-D block is slower); float32 holds the indices
    # exactly, inf = no target
    plane = (2, wy1 - wy0, wx1 - wx0)
    last = torch.empty((lz, *plane), dtype=torch.float32)
    cur = torch.full(plane, -math.inf, dtype=torch.float32)
    for i in range(z1 - wz0):
        cur.masked_fill_(targets[i], i)
        if i >= z0 - wz0:
            last[i - (z0 - wz0)] = cur
    nxt = torch.empty_like(last)
    cur.fill_(math.inf)
    for i in range(wz1 - wz0 - 1, z0 - wz0 - 1, -1):
        cur.masked_fill_(targets[i], i)
        if i < z1 - wz0:
            nxt[i - (z0 - wz0)] = cur
    iz = torch.arange(z0 - wz0, z1 - wz0, dtype=torch.float32).reshape(-1, 1, 1, 1)
    dz = torch.minimum(iz - last, nxt - iz).to(wt)  # (Sz, 2, y, x) vertices
    del last, nxt, targets
    dz.mul_(sz)
    dz.mul_(dz)  # (dz s_z)^2, as scipy squares the scaled offset
    # pad y / x to the full +-K; beyond the grid there is no vertex (inf never wins)
    g1 = torch.full((lz, 2, ly + 2 * ky, lx + 2 * kx), math.inf, dtype=wt)
    g1[:, :, wy0 - (y0 - ky) : wy1 - (y0 - ky), wx0 - (x0 - kx) : wx1 - (x0 - kx)] = dz
    del dz
    out = torch.empty((lz, ly, lx), dtype=wt)
    inside = occ_t[z0:z1, y0:y1, x0:x1]
    wy = [(o * sy) ** 2 for o in range(ky + 1)]
    wx = [(o * sx) ** 2 for o in range(kx + 1)]
    # z chunks of ~1 MB keep the y and x passes in cache (2-5x faster than whole blocks)
    step = max(1, (1 << 20) // (g1[0].numel() * 8))
    for c0 in range(0, lz, step):
        c1 = min(c0 + step, lz)
        g = g1[c0:c1]
        g2 = g[:, :, ky : ky + ly].clone()  # (c, 2, Sy, Sx + 2 Kx)
        tmp = torch.empty_like(g2)
        for o in range(1, ky + 1):  # min(a, b) + w == min(a + w, b + w) exactly
            torch.minimum(g[:, :, ky + o : ky + o + ly], g[:, :, ky - o : ky - o + ly], out=tmp)
            tmp.add_(wy[o])
            torch.minimum(g2, tmp, out=g2)
        g3 = g2[..., kx : kx + lx].clone()  # (c, 2, Sy, Sx)
        tmp = torch.empty_like(g3)
        for o in range(1, kx + 1):
            torch.minimum(g2[..., kx + o : kx + o + lx], g2[..., kx - o : kx - o + lx], out=tmp)
            tmp.add_(wx[o])
            torch.minimum(g3, tmp, out=g3)
        g3.sqrt_()
        vals = torch.where(inside[c0:c1], voxel - g3[:, 1], g3[:, 0])
        out[c0:c1] = vals.clamp_(-truncation, truncation)
    return out


def truncated_signed_distance(
    occupancy: np.ndarray, spacing: Sequence[float], truncation: float = DEFAULT_TRUNCATION
) -> np.ndarray:
    """`point_cloud.signed_distance_from_occupancy` clamped to [-truncation, truncation].

    Computed by the windowed separable transform of the module docstring, which is cheaper
    than two full `distance_transform_edt` calls when the truncation is a few voxels.

    Args:
        occupancy: (Z, Y, X) bool, True = occupied; at least one vertex occupied.
        spacing: (3,) vertex spacing [world units], ordered (x, y, z).
        truncation: clamp [world units], > 0.

    Returns:
        (Z, Y, X) float64 truncated signed distance [world units], negative inside.
    """
    occ = np.asarray(occupancy, dtype=bool)
    if occ.ndim != 3:
        raise UserInputError(f"occupancy must be a (Z, Y, X) grid, got shape {occ.shape}.")
    if not occ.any():
        raise UserInputError("the occupancy grid is empty: there is no obstacle inside the grid.")
    tau = _positive(truncation, "truncation")
    sp = [float(s) for s in spacing]
    box = tuple((0, n) for n in occ.shape)
    return _windowed_tsdf(occ, (sp[2], sp[1], sp[0]), tau, box).numpy()


# ------------------------------------------------------------------------- the updater
@dataclass(frozen=True)
class SDFUpdate:
    """What `IncrementalPointCloudSDF.update` did.

    sdf: the field after the update (the very same object as before when nothing changed).
    changed: whether any vertex's occupancy changed.
    full_rebuild: whether the whole grid was recomputed (large change, or `rebuild`).
    changed_voxels: number of vertices whose occupancy flipped.
    region: ((z0, z1), (y0, y1), (x0, x1)) half-open vertex ranges that were recomputed
        (the whole grid on a full rebuild; None when nothing changed).
    region_lower, region_upper: (3,) world corners of `region` [world units], (x, y, z);
        None when nothing changed.
    region_voxels: vertices recomputed (0 when nothing changed).
    seconds: wall time of the update, occupancy included [s].
    """

    sdf: GridSDF
    changed: bool
    full_rebuild: bool
    changed_voxels: int
    region: tuple[tuple[int, int], ...] | None
    region_lower: tuple[float, float, float] | None
    region_upper: tuple[float, float, float] | None
    region_voxels: int
    seconds: float


class IncrementalPointCloudSDF:
    """A truncated point-cloud distance field kept up to date as the cloud changes.

    Args:
        points: (P, 3) first point cloud [world units].
        lower, upper: (3,) grid corners [world units], (x, y, z).
        resolution: vertices per axis, an int or (x, y, z) ints.
        fill: "columns" (default), "holes" or "none", as `point_cloud.point_cloud_sdf`.
        truncation: clamp of the field [world units], > 0; see `required_truncation`.
        rebuild_fraction: recompute the whole grid when the region to update holds more
            than this fraction of its vertices, in (0, 1].
        dtype, device: of the field's values.

    `sdf` equals ``point_cloud_sdf(points, ...).values.clamp(-truncation, truncation)`` for
    the latest cloud (module docstring: why the local update is exact; float64 up to ties
    between equidistant vertices, float32 to float32 rounding).
    """

    def __init__(
        self,
        points: Tensor,
        lower: Sequence[float],
        upper: Sequence[float],
        resolution: int | Sequence[int] = 128,
        *,
        fill: str = "columns",
        truncation: float = DEFAULT_TRUNCATION,
        rebuild_fraction: float = 0.5,
        dtype: torch.dtype = torch.float64,
        device=None,
    ):
        if fill not in FILLS:
            raise UserInputError(f"fill={fill!r} is unknown; choose one of {list(FILLS)}.")
        self.lower, self.upper, self.resolution = _grid(lower, upper, resolution)
        self.truncation = _positive(truncation, "truncation")
        self.rebuild_fraction = _positive(rebuild_fraction, "rebuild_fraction")
        if self.rebuild_fraction > 1:
            raise UserInputError(
                f"rebuild_fraction={rebuild_fraction} must be in (0, 1] (a fraction of the grid)."
            )
        self.fill = fill
        self.dtype = dtype
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.spacing = tuple(
            (h - l) / (r - 1)
            for l, h, r in zip(self.lower, self.upper, self.resolution, strict=True)
        )
        self._spacing_zyx = (self.spacing[2], self.spacing[1], self.spacing[0])
        self._k = _margins(self._spacing_zyx, self.truncation + min(self.spacing))
        self._occ = self._occupancy(points, "IncrementalPointCloudSDF")
        self._sdf = self._full()

    # ---------------------------------------------------------------- properties
    @property
    def sdf(self) -> GridSDF:
        """The current truncated field, values (Z, Y, X) [world units]."""
        return self._sdf

    @property
    def occupancy(self) -> np.ndarray:
        """(Z, Y, X) bool occupancy of the latest cloud (read-only view)."""
        view = self._occ.view()
        view.flags.writeable = False
        return view

    @property
    def margin(self) -> tuple[int, int, int]:
        """(x, y, z) vertices the changed box is dilated by: floor((truncation + voxel) / s)."""
        kz, ky, kx = self._k
        return (kx, ky, kz)

    def __repr__(self) -> str:
        return (
            f"IncrementalPointCloudSDF(resolution={self.resolution}, lower={list(self.lower)}, "
            f"upper={list(self.upper)}, fill={self.fill!r}, truncation={self.truncation})"
        )

    def check_safety_radius(self, safety_radius: float, sphere_radius: float = 0.0) -> None:
        """Raise UserInputError unless truncation >= `required_truncation` (rewards exact).

        Args:
            safety_radius: eps of the obstacle reward [world units].
            sphere_radius: largest collision sphere read at its centre [world units].
        """
        need = required_truncation(safety_radius, self.spacing, sphere_radius)
        if self.truncation < need:
            raise UserInputError(
                f"truncation={self.truncation} is below safety_radius + sphere_radius + cell "
                f"diagonal = {need:.4g}: the truncated field would change the obstacle reward; "
                f"build IncrementalPointCloudSDF with truncation >= {need:.4g}."
            )

    # ---------------------------------------------------------------- internals
    def _occupancy(self, points, where: str) -> np.ndarray:
        p = _points(points, where)
        # the column fill of `occupancy_grid` as a top-down scan of (Y, X) slices: the same
        # result, ~20x faster than its cumulative OR over the (Z, Y, X) block at 128^3
        fill = "none" if self.fill == "columns" else self.fill
        try:
            occ = occupancy_grid(torch.from_numpy(p), self.lower, self.upper, self.resolution, fill)
        except UserInputError as e:
            raise UserInputError(f"{where}: {e}") from None
        if self.fill == "columns":
            for z in range(occ.shape[0] - 2, -1, -1):
                np.logical_or(occ[z], occ[z + 1], out=occ[z])
        return occ

    def _full(self) -> GridSDF:
        values = truncated_signed_distance(self._occ, self.spacing, self.truncation)
        values = torch.from_numpy(values).to(dtype=self.dtype, device=self.device)
        return GridSDF(values, self.lower, self.upper)

    @staticmethod
    def _since(t0: float) -> float:
        return time.perf_counter() - t0

    def _world(self, box) -> tuple[tuple[float, ...], tuple[float, ...]]:
        (z0, z1), (y0, y1), (x0, x1) = box
        lo_idx, hi_idx = (x0, y0, z0), (x1 - 1, y1 - 1, z1 - 1)
        lo = tuple(l + i * s for l, i, s in zip(self.lower, lo_idx, self.spacing, strict=True))
        hi = tuple(l + i * s for l, i, s in zip(self.lower, hi_idx, self.spacing, strict=True))
        return lo, hi

    # ---------------------------------------------------------------- updates
    def update(self, points: Tensor) -> SDFUpdate:
        """Bring the field up to date with a new cloud.

        Args:
            points: (P, 3) the whole new cloud [world units] (not a difference).

        Returns:
            `SDFUpdate`; its `sdf` (also `self.sdf`) is a new `GridSDF` when anything
            changed, the previous object otherwise.

        Raises:
            UserInputError: points not (P, 3), empty, non-finite, or none inside the grid;
                the held field is then left as it was.
        """
        t0 = time.perf_counter()
        new = self._occupancy(points, "IncrementalPointCloudSDF.update")
        diff = new ^ self._occ
        zs = np.flatnonzero(diff.any(axis=(1, 2)))
        if zs.size == 0:
            self._occ = new
            return SDFUpdate(self._sdf, False, False, 0, None, None, None, 0, self._since(t0))
        plane = diff[zs[0] : zs[-1] + 1].any(axis=0)  # (Y, X)
        ys, xs = np.flatnonzero(plane.any(axis=1)), np.flatnonzero(plane.any(axis=0))
        n_changed = int(np.count_nonzero(diff[zs[0] : zs[-1] + 1]))
        shape = new.shape
        box = tuple(
            (max(int(a[0]) - k, 0), min(int(a[-1]) + 1 + k, n))
            for a, k, n in zip((zs, ys, xs), self._k, shape, strict=True)
        )
        volume = math.prod(b - a for a, b in box)
        self._occ = new
        if volume > self.rebuild_fraction * new.size:
            self._sdf = self._full()
            full_box = tuple((0, n) for n in shape)
            lo, hi = self._world(full_box)
            return SDFUpdate(
                self._sdf, True, True, n_changed, full_box, lo, hi, new.size, self._since(t0)
            )
        work = torch.float32 if self.dtype == torch.float32 else torch.float64
        region = _windowed_tsdf(new, self._spacing_zyx, self.truncation, box, work)
        values = self._sdf.values.clone()
        values[_box_slices(box)] = region.to(dtype=values.dtype, device=values.device)
        self._sdf = _same_grid(self._sdf, values)
        lo, hi = self._world(box)
        return SDFUpdate(self._sdf, True, False, n_changed, box, lo, hi, volume, self._since(t0))

    def rebuild(self, points: Tensor) -> SDFUpdate:
        """Recompute the whole field for `points` (same arguments and result as `update`)."""
        t0 = time.perf_counter()
        new = self._occupancy(points, "IncrementalPointCloudSDF.rebuild")
        n_changed = int(np.count_nonzero(new ^ self._occ))
        self._occ = new
        self._sdf = self._full()
        box = tuple((0, n) for n in new.shape)
        lo, hi = self._world(box)
        return SDFUpdate(
            self._sdf, n_changed > 0, True, n_changed, box, lo, hi, new.size, self._since(t0)
        )


def _same_grid(like: GridSDF, values: Tensor) -> GridSDF:
    """A GridSDF on `like`'s box with new `values` (finite by construction: no re-check)."""
    out = GridSDF.__new__(GridSDF)
    out.values = values
    out.lower, out.upper = like.lower, like.upper
    return out


# ------------------------------------------------------------------ moving-obstacle scans
class BackgroundScanner:
    """Depth-camera scans of a static scene with moving obstacles, the static part cast once.

    The rays of `camera` are cast against `static` once (`depth_camera.cast_rays`); each
    `scan` casts them only against the moving primitives and keeps, per pixel, the nearer
    hit. With `remember_background` (default) the cloud is the whole background cloud plus
    the pixels where a moving obstacle is in front of it -- a background model, as an online
    loop keeps one: what a moving obstacle hides is remembered, not removed, and the static
    points keep the noise of their first scan, so an update sees only what moved. Without it
    the cloud is exactly what the camera sees now (`depth_camera.synthetic_scan` of
    ``static + moving``, noise aside).

    Args:
        static: 3-D `Box` / `Sphere` obstacles that do not move (table, boxes, ...).
        camera: the depth camera (`depth_camera.PinholeCamera`).
        generator: noise of the background scan (None: noise free).
        remember_background: see above.
        dtype, device: of the rays and the returned points.
    """

    def __init__(
        self,
        static: Sequence[Primitive],
        camera: PinholeCamera = DEFAULT_CAMERA,
        generator: torch.Generator | None = None,
        *,
        remember_background: bool = True,
        dtype: torch.dtype = torch.float64,
        device=None,
    ):
        self.camera = camera
        self.remember_background = bool(remember_background)
        self._origin, self._dirs, self._cos = camera.rays(dtype, device)
        self._t_static = cast_rays(self._origin, self._dirs, tuple(static))  # (R,) [m]
        depth = self._t_static * self._cos
        self._seen = torch.isfinite(depth) & (depth <= camera.max_range)
        self._background = self._points(self._t_static, self._seen, generator)

    def _points(self, t: Tensor, keep: Tensor, generator) -> Tensor:
        depth = (t * self._cos)[keep]  # along the optical axis [m]
        dirs, cos = self._dirs[keep], self._cos[keep]
        if generator is not None:
            std = self.camera.noise_a + self.camera.noise_b * depth**2
            noise = torch.randn(
                depth.shape, generator=generator, dtype=depth.dtype, device=generator.device
            )
            depth = depth + std * noise.to(device=depth.device)
        return self._origin + dirs * (depth / cos)[:, None]

    @property
    def background(self) -> Tensor:
        """(P0, 3) the static scene's cloud [m]."""
        return self._background

    def scan(self, moving: Sequence[Primitive], generator: torch.Generator | None = None) -> Tensor:
        """Cloud of the scene with the moving obstacles at their current poses.

        Args:
            moving: 3-D `Box` / `Sphere` obstacles at this step.
            generator: noise of the moving obstacles' points (None: noise free).

        Returns:
            (P, 3) world points [m]: the background (all of it, or the pixels not hidden by a
            moving obstacle) followed by the moving obstacles' points.
        """
        t_move = cast_rays(self._origin, self._dirs, tuple(moving))
        depth = t_move * self._cos
        front = (t_move < self._t_static) & torch.isfinite(depth)
        front &= depth <= self.camera.max_range
        moving_pts = self._points(t_move, front, generator)
        if self.remember_background:
            back = self._background
        else:
            back = self._background[(~front)[self._seen]]
        return torch.cat([back, moving_pts])
