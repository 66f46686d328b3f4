"""Signed distance grids from triangle meshes (STL / OBJ / PLY through trimesh).

Obstacle geometry given as a closed (watertight) triangle mesh becomes a `GridSDF` (the
d_dist of the obstacle reward, seed eq. 3.2) on the vertices of a regular grid:

1. **Narrow band, exact.** The surface is sampled densely (at least two samples per voxel
   side, plus the mesh vertices); the grid vertices within two voxels of a sample form the
   band. There the signed distance is exact: `trimesh.proximity.signed_distance`, whose
   sign convention is *positive inside*; it is flipped here, so the grid is **negative
   inside, positive outside**, like every SDF of this package.
2. **Far field, propagated.** Every other vertex takes the sign of its nearest band vertex
   b (Euclidean distance transform with indices) and the magnitude ``|p - b| + |d(b)|``,
   an upper bound of the true distance that exceeds it by at most about one voxel
   diagonal. The band separates inside from outside, so the signs are right; distances
   far from the surface matter little for collisions.

Exact distances are only computed near the surface because trimesh's closest-point query
costs little there and a lot far from it (it may test every triangle). The mesh must be
watertight (closed, consistently oriented), or "inside" means nothing; trimesh merges
duplicate vertices on loading (STL files store every triangle separately).

`mesh_sdf_from_file` caches grids per (file, modification time, grid, scale, dtype,
device) within the process.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene.grid_sdf import GridSDF
from torch_demoopt.scene.point_cloud import _check_path, _grid, cached_by_file

__all__ = ["MESH_FORMATS", "clear_cache", "load_mesh", "mesh_sdf", "mesh_sdf_from_file"]

MESH_FORMATS = (".stl", ".obj", ".ply")
_BAND_VOXELS = 2
_CACHE: OrderedDict[tuple, GridSDF] = OrderedDict()


def load_mesh(path: str | os.PathLike, *, scale: float = 1.0):
    """Read a closed triangle mesh.

    Args:
        path: ``.stl``, ``.obj`` or ``.ply`` file; several bodies in one file are merged.
        scale: multiplies the coordinates into world units (0.001 for a file in mm).

    Returns:
        `trimesh.Trimesh` [world units] with outward normals.

    Raises:
        UserInputError: missing, empty or unreadable file, unknown format, no triangles,
            non-finite vertices, a mesh that is not watertight.
    """
    import trimesh

    path = Path(path)
    _check_path(path, "mesh")
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise UserInputError(
            f"{path}: unsupported mesh format {suffix or '(no suffix)'!r}; use one of "
            f"{list(MESH_FORMATS)}."
        )
    if not (math.isfinite(scale) and scale > 0):
        raise UserInputError(f"mesh scale={scale} must be a positive number.")
    try:
        mesh = trimesh.load(path, file_type=suffix[1:], force="mesh")
    except Exception as e:  # noqa: BLE001 - trimesh raises many types on bad files
        raise UserInputError(
            f"{path}: cannot read as a {suffix} mesh ({type(e).__name__}: {e})."
        ) from None
    faces = getattr(mesh, "faces", None)
    if faces is None or len(faces) == 0:
        raise UserInputError(
            f"{path}: holds no triangles; a mesh obstacle needs faces (for a point cloud use "
            "scene.source=point_cloud)."
        )
    v = np.asarray(mesh.vertices)
    if v.ndim != 2 or v.shape[1] != 3:
        raise UserInputError(f"{path}: vertices have shape {tuple(v.shape)}, expected (V, 3).")
    if not np.isfinite(v).all():
        raise UserInputError(f"{path}: has non-finite (NaN/inf) vertex coordinates.")
    if not mesh.is_watertight:
        raise UserInputError(
            f"{path}: the mesh is not watertight (it has holes or open edges), so its inside is "
            "undefined; close it (e.g. trimesh.repair.fill_holes, or a mesh tool) or use its "
            "points with scene.source=point_cloud and scene.fill=columns."
        )
    if scale != 1.0:
        mesh.apply_scale(float(scale))
    trimesh.repair.fix_normals(mesh)  # consistent winding, normals pointing outwards
    return mesh


def mesh_sdf(
    mesh,
    lower: Sequence[float],
    upper: Sequence[float],
    resolution: int | Sequence[int] = 96,
    *,
    dtype: torch.dtype = torch.float64,
    device=None,
    seed: int = 0,
) -> GridSDF:
    """Signed distance grid of a watertight mesh (method in the module docstring).

    Args:
        mesh: `trimesh.Trimesh`, watertight, in world units.
        lower, upper: (3,) grid corners [world units], (x, y, z).
        resolution: vertices per axis, an int or (x, y, z) ints.
        dtype, device: of the grid values.
        seed: of the surface sampling that finds the band (the values in the band are exact).

    Returns:
        GridSDF over [lower, upper], negative inside.
    """
    import trimesh
    from scipy.ndimage import binary_dilation, distance_transform_edt

    lo, hi, res = _grid(lower, upper, resolution)
    lo_a, hi_a, n = np.array(lo), np.array(hi), np.array(res)
    spacing = (hi_a - lo_a) / (n - 1)  # (x, y, z)
    h = float(spacing.min())
    count = int(math.ceil(2.0 * float(mesh.area) / (0.5 * h) ** 2)) + 1
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    samples = np.concatenate([np.asarray(samples), np.asarray(mesh.vertices)], axis=0)
    idx = np.rint((samples - lo_a) / spacing).astype(np.int64)
    inside_grid = ((idx >= 0) & (idx < n)).all(axis=1)
    idx = idx[inside_grid]

    shape = (res[2], res[1], res[0])  # (Z, Y, X)
    hit = np.zeros(shape, dtype=bool)
    hit[idx[:, 2], idx[:, 1], idx[:, 0]] = True
    cube = np.ones((2 * _BAND_VOXELS + 1,) * 3, dtype=bool)
    band = binary_dilation(hit, structure=cube) if hit.any() else hit

    axes = [lo_a[a] + spacing[a] * np.arange(res[a]) for a in range(3)]
    values = np.empty(shape, dtype=np.float64)
    if band.any():
        kz, ky, kx = np.nonzero(band)
        pts = np.stack([axes[0][kx], axes[1][ky], axes[2][kz]], axis=1)
        values[band] = -trimesh.proximity.signed_distance(mesh, pts)  # trimesh: + inside
        if not band.all():
            sampling = (spacing[2], spacing[1], spacing[0])
            dist, (iz, iy, ix) = distance_transform_edt(
                ~band, sampling=sampling, return_indices=True
            )
            far = ~band
            near_val = values[iz[far], iy[far], ix[far]]
            values[far] = np.sign(near_val) * (dist[far] + np.abs(near_val))
    else:
        # the surface does not enter the grid: the whole grid is inside or outside
        centre = np.array([[(l + u) / 2 for l, u in zip(lo, hi, strict=True)]])
        d0 = -float(trimesh.proximity.signed_distance(mesh, centre)[0])
        kz, ky, kx = np.meshgrid(*(np.arange(s) for s in shape), indexing="ij")
        pts = np.stack([axes[0][kx], axes[1][ky], axes[2][kz]], axis=-1)
        closest = np.asarray(trimesh.proximity.closest_point(mesh, pts.reshape(-1, 3))[1])
        values = math.copysign(1.0, d0) * closest.reshape(shape)
    return GridSDF(torch.from_numpy(values).to(dtype=dtype, device=device), lo, hi)


def mesh_sdf_from_file(
    path: str | os.PathLike,
    lower: Sequence[float],
    upper: Sequence[float],
    resolution: int | Sequence[int] = 96,
    *,
    scale: float = 1.0,
    dtype: torch.dtype = torch.float64,
    device=None,
) -> GridSDF:
    """`mesh_sdf` of a file (`load_mesh`), cached within the process."""
    p = Path(path)
    _check_path(p, "mesh")
    lo, hi, res = _grid(lower, upper, resolution)
    return cached_by_file(
        _CACHE,
        p,
        (lo, hi, res, float(scale), dtype, str(device)),
        lambda: mesh_sdf(load_mesh(p, scale=scale), lo, hi, res, dtype=dtype, device=device),
    )


def clear_cache() -> None:
    """Forget the grids cached by `mesh_sdf_from_file`."""
    _CACHE.clear()
