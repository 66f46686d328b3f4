"""Signed distance grids from point clouds (PLY / PCD / NPY), as from a depth camera.

The seed builds its distance field from a Kinect point cloud (section 4.3.1, with MoveIt's
propagation distance field); this module does the same in three steps on the vertices of
a regular grid (the `GridSDF` layout: values (Z, Y, X), bounds ordered (x, y, z)):

1. **Occupancy.** Every point marks the grid vertex nearest to it. Points outside the grid
   box in x or y, or below it, are dropped; points above it are clamped onto the top layer
   (so an obstacle taller than the grid still fills its columns).
2. **Fill** (`fill`): a camera sees surfaces, not volumes, so the inside is inferred:
   ``"columns"`` (default): every vertex below an occupied vertex in its z column is
   occupied -- what a camera looking down cannot see under a surface is treated as solid
   (right for a table top scene; overhangs are filled). ``"holes"``: the inside of closed
   surfaces (`scipy.ndimage.binary_fill_holes`), for complete 3-D scans. ``"none"``: only
   the observed vertices (obstacles become shells one voxel thick).
3. **Signed distance** by two Euclidean distance transforms (`distance_transform_edt`, with
   the anisotropic spacing): a free vertex gets its distance to the nearest occupied vertex;
   an occupied vertex gets minus (its distance to the nearest free vertex less one voxel,
   the smallest spacing). The zero level therefore runs through the outermost occupied
   vertices, which are the vertices the surface points fell on: a surface point lies within
   half a voxel of its vertex, so the estimate is unbiased rather than inflated.

**Sign**: negative inside occupied space, positive in free space, in world units (the
cloud's units times `scale`). **Resolution**: the surface is known to about one voxel,
``|error| <~ sqrt(3)/2 * spacing + the point noise`` for surfaces the cloud samples densely
(points closer than a voxel); between the grid vertices the field is trilinear.
Memory: a 128^3 grid is 2 M vertices, 16 MB of float64 values plus ~40 MB of temporaries
while building.

`point_cloud_sdf_from_file` caches its grids per (file, modification time, grid, fill,
dtype, device) within the process, so a run that asks for the same scene again (several
goals, a sweep in one process) builds it once.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene.grid_sdf import GridSDF, _per_axis, _resolution

__all__ = [
    "FILLS",
    "POINT_CLOUD_FORMATS",
    "clear_cache",
    "load_point_cloud",
    "occupancy_grid",
    "point_cloud_sdf",
    "point_cloud_sdf_from_file",
    "save_point_cloud",
    "signed_distance_from_occupancy",
]

FILLS = ("columns", "holes", "none")
POINT_CLOUD_FORMATS = (".ply", ".pcd", ".npy")
_CACHE: OrderedDict[tuple, GridSDF] = OrderedDict()
_CACHE_SIZE = 4


# ----------------------------------------------------------------------------- file input
def _check_path(path: Path, what: str) -> None:
    if not path.exists():
        raise UserInputError(
            f"{path}: {what} file not found; check the path (cwd is {os.getcwd()})."
        )
    if path.is_dir():
        raise UserInputError(f"{path}: is a directory, expected a {what} file.")
    if path.stat().st_size == 0:
        raise UserInputError(f"{path}: {what} file is empty.")


def _check_points(pts: np.ndarray, source: str) -> np.ndarray:
    if pts.dtype.kind not in "biuf":
        raise UserInputError(f"{source}: point coordinates of type {pts.dtype} are not numbers.")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise UserInputError(
            f"{source}: expected points of shape (P, 3) with columns x, y, z, got "
            f"{tuple(pts.shape)}."
        )
    if pts.shape[0] == 0:
        raise UserInputError(f"{source}: the point cloud has no points.")
    pts = np.asarray(pts, dtype=np.float64)
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise UserInputError(
            f"{source}: point {i} is {pts[i].tolist()} ({int(bad.sum())} non-finite point(s) in "
            "all); drop invalid depth pixels (NaN/inf) first."
        )
    return pts


def _read_npy(path: Path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as e:
        raise UserInputError(
            f"{path}: cannot read as a .npy array ({e}); store a plain float array."
        ) from None
    except (OSError, EOFError) as e:
        raise UserInputError(f"{path}: not a readable .npy file ({e}).") from None
    if isinstance(arr, np.lib.npyio.NpzFile):  # pragma: no cover - np.load of a zip
        raise UserInputError(f"{path}: is an .npz archive; save the points with np.save(path, P).")
    return arr


def _read_ply(path: Path) -> np.ndarray:
    import trimesh

    try:
        geom = trimesh.load(path, file_type="ply", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many types on bad files
        raise UserInputError(
            f"{path}: cannot read as a PLY file ({type(e).__name__}: {e})."
        ) from None
    vertices = getattr(geom, "vertices", None)
    if vertices is None:
        raise UserInputError(f"{path}: the PLY file holds no vertex element (no x, y, z points).")
    return np.asarray(vertices)


_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
}


def _read_pcd(path: Path) -> np.ndarray:
    """PCD v0.7 (ascii or binary; not binary_compressed), fields x, y, z."""
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise UserInputError(f"{path}: PCD header has no DATA line; not a PCD file?")
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n = (
            int(header["POINTS"][0])
            if "POINTS" in header
            else int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
        )
        data_kind = header["DATA"][0].lower()
    except (KeyError, ValueError, IndexError) as e:
        raise UserInputError(
            f"{path}: incomplete PCD header ({e!r}); need FIELDS, SIZE, TYPE, POINTS, DATA."
        ) from None
    if not all(f in fields for f in ("x", "y", "z")):
        raise UserInputError(f"{path}: PCD fields {fields} lack x, y and z.")
    if not (len(sizes) == len(types) == len(counts) == len(fields)):
        raise UserInputError(f"{path}: PCD header FIELDS/SIZE/TYPE/COUNT have different lengths.")
    cols = []
    for f, s, t, c in zip(fields, sizes, types, counts, strict=True):
        if (t.upper(), s) not in _PCD_TYPES:
            raise UserInputError(f"{path}: PCD field {f!r} has unsupported TYPE {t} SIZE {s}.")
        cols.append((f, _PCD_TYPES[(t.upper(), s)], c))
    if data_kind == "ascii":
        text = raw[offset:].decode("ascii", errors="replace").split()
        width = sum(c for _, _, c in cols)
        if n == 0 or not text:
            raise UserInputError(f"{path}: the point cloud has no points.")
        if len(text) != n * width:
            raise UserInputError(
                f"{path}: PCD declares {n} points of {width} values but holds {len(text)} values."
            )
        try:
            table = np.asarray(text, dtype=np.float64).reshape(n, width)
        except ValueError as e:
            raise UserInputError(f"{path}: PCD data are not numbers ({e}).") from None
        starts = np.cumsum([0] + [c for _, _, c in cols])
        idx = [int(starts[fields.index(a)]) for a in ("x", "y", "z")]
        return table[:, idx]
    if data_kind == "binary":
        dt = np.dtype([(f, "<" + t, (c,)) if c > 1 else (f, "<" + t) for f, t, c in cols])
        need = n * dt.itemsize
        if n == 0:
            raise UserInputError(f"{path}: the point cloud has no points.")
        if len(raw) - offset < need:
            raise UserInputError(
                f"{path}: PCD declares {n} points ({need} bytes) but holds "
                f"{len(raw) - offset} bytes."
            )
        rec = np.frombuffer(raw, dtype=dt, count=n, offset=offset)
        return np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    raise UserInputError(
        f"{path}: PCD DATA {data_kind!r} is not supported (ascii or binary); convert "
        "binary_compressed clouds, e.g. with pcl_convert_pcd_ascii_binary."
    )


def load_point_cloud(
    path: str | os.PathLike, *, scale: float = 1.0, dtype: torch.dtype = torch.float64
) -> Tensor:
    """Read a point cloud.

    Args:
        path: ``.ply`` (vertices of any PLY, via trimesh), ``.pcd`` (ascii or binary, fields
            x y z) or ``.npy`` (a (P, 3) array).
        scale: multiplies the coordinates into world units (0.001 for a file in mm).
        dtype: of the returned tensor.

    Returns:
        (P, 3) points [world units].

    Raises:
        UserInputError: missing or empty file, unknown format, unreadable content, wrong
            shape, no points, non-finite points.
    """
    path = Path(path)
    _check_path(path, "point-cloud")
    if not (np.isfinite(scale) and scale > 0):
        raise UserInputError(f"point-cloud scale={scale} must be a positive number.")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        pts = _read_npy(path)
    elif suffix == ".ply":
        pts = _read_ply(path)
    elif suffix == ".pcd":
        pts = _read_pcd(path)
    else:
        raise UserInputError(
            f"{path}: unsupported point-cloud format {suffix or '(no suffix)'!r}; use one of "
            f"{list(POINT_CLOUD_FORMATS)}."
        )
    pts = _check_points(np.asarray(pts), str(path))
    return torch.from_numpy(pts * float(scale)).to(dtype)


def save_point_cloud(path: str | os.PathLike, points: Tensor) -> Path:
    """Write (P, 3) points as binary little-endian PLY (float32), ``.npy`` or ascii ``.pcd``."""
    path = Path(path)
    pts = _check_points(np.asarray(torch.as_tensor(points).detach().cpu()), "save_point_cloud")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        np.save(path, pts)
    elif suffix == ".ply":
        head = (
            "ply\nformat binary_little_endian 1.0\ncomment torch_demoopt point cloud\n"
            f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\n"
            "end_header\n"
        )
        with open(path, "wb") as f:
            f.write(head.encode("ascii"))
            f.write(pts.astype("<f4").tobytes())
    elif suffix == ".pcd":
        head = (
            "# .PCD v0.7 - torch_demoopt point cloud\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
            f"TYPE F F F\nCOUNT 1 1 1\nWIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
            f"POINTS {len(pts)}\nDATA ascii\n"
        )
        body = "\n".join(f"{x:.6g} {y:.6g} {z:.6g}" for x, y, z in pts)
        path.write_text(head + body + "\n")
    else:
        raise UserInputError(
            f"{path}: cannot write point-cloud format {suffix!r}; use {list(POINT_CLOUD_FORMATS)}."
        )
    return path


# ------------------------------------------------------------------------------ the grid
def _grid(lower, upper, resolution) -> tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...]]:
    lo = _per_axis(lower, 3, "grid lower bound")
    hi = _per_axis(upper, 3, "grid upper bound")
    if any(h <= l for l, h in zip(lo, hi, strict=True)):
        raise UserInputError(
            f"grid bounds must satisfy lower < upper on every axis, got lower={list(lo)}, "
            f"upper={list(hi)}."
        )
    return lo, hi, _resolution(resolution, 3)


def occupancy_grid(
    points: Tensor,
    lower: Sequence[float],
    upper: Sequence[float],
    resolution: int | Sequence[int],
    fill: str = "columns",
) -> np.ndarray:
    """Occupied grid vertices of a point cloud (steps 1-2 of the module docstring).

    Args:
        points: (P, 3) points [world units].
        lower, upper: (3,) grid corners [world units], (x, y, z).
        resolution: vertices per axis, an int or (x, y, z) ints.
        fill: "columns", "holes" or "none".

    Returns:
        (Z, Y, X) bool numpy array.

    Raises:
        UserInputError: bad fill, bad grid, or no point inside the grid.
    """
    if fill not in FILLS:
        raise UserInputError(f"scene.fill={fill!r} is unknown; choose one of {list(FILLS)}.")
    lo, hi, res = _grid(lower, upper, resolution)
    p = np.asarray(torch.as_tensor(points).detach().cpu(), dtype=np.float64)
    p = _check_points(p, "occupancy_grid")
    lo_a, hi_a, n = np.array(lo), np.array(hi), np.array(res)
    spacing = (hi_a - lo_a) / (n - 1)
    idx = np.rint((p - lo_a) / spacing)  # (P, 3) nearest vertex, (x, y, z)
    keep = (idx[:, 0] >= 0) & (idx[:, 0] < n[0]) & (idx[:, 1] >= 0) & (idx[:, 1] < n[1])
    keep &= idx[:, 2] >= 0  # below the grid: nothing there to fill
    idx = idx[keep].astype(np.int64)
    if idx.shape[0] == 0:
        raise UserInputError(
            f"none of the {len(p)} points lies inside the grid lower={list(lo)}, upper={list(hi)}; "
            "set scene.grid_lower / scene.grid_upper around the scene (or check scene.scale)."
        )
    idx[:, 2] = np.minimum(idx[:, 2], n[2] - 1)  # above the grid: clamp onto the top layer
    occ = np.zeros((res[2], res[1], res[0]), dtype=bool)  # (Z, Y, X)
    occ[idx[:, 2], idx[:, 1], idx[:, 0]] = True
    if fill == "columns":
        # reversed cumulative OR along z: occupied below the highest occupied vertex
        occ = np.logical_or.accumulate(occ[::-1], axis=0)[::-1]
    elif fill == "holes":
        from scipy.ndimage import binary_fill_holes

        occ = binary_fill_holes(occ)
    return np.ascontiguousarray(occ)


def signed_distance_from_occupancy(occupancy: np.ndarray, spacing: Sequence[float]) -> np.ndarray:
    """Signed distance (step 3 of the module docstring) of a (Z, Y, X) occupancy grid.

    Args:
        occupancy: (Z, Y, X) bool, True = occupied.
        spacing: (3,) vertex spacing [world units], ordered (x, y, z).

    Returns:
        (Z, Y, X) float64 signed distance [world units], negative inside.
    """
    from scipy.ndimage import distance_transform_edt

    occ = np.asarray(occupancy, dtype=bool)
    sampling = (float(spacing[2]), float(spacing[1]), float(spacing[0]))  # (z, y, x) axes
    if not occ.any():
        raise UserInputError("the occupancy grid is empty: there is no obstacle inside the grid.")
    voxel = min(sampling)
    outside = distance_transform_edt(~occ, sampling=sampling)  # 0 on occupied vertices
    if occ.all():
        inside = np.full(occ.shape, float(np.sum(np.array(sampling) * np.array(occ.shape))))
    else:
        inside = distance_transform_edt(occ, sampling=sampling)  # 0 on free vertices
    return np.where(occ, voxel - inside, outside)


def point_cloud_sdf(
    points: Tensor,
    lower: Sequence[float],
    upper: Sequence[float],
    resolution: int | Sequence[int] = 128,
    *,
    fill: str = "columns",
    dtype: torch.dtype = torch.float64,
    device=None,
) -> GridSDF:
    """Signed distance grid of a point cloud (module docstring: method, sign, resolution).

    Args:
        points: (P, 3) points [world units].
        lower, upper: (3,) grid corners [world units], (x, y, z).
        resolution: vertices per axis, an int or (x, y, z) ints.
        fill: "columns" (default, camera looking down), "holes" (closed scans) or "none".
        dtype, device: of the grid values.

    Returns:
        GridSDF over [lower, upper], negative inside.
    """
    lo, hi, res = _grid(lower, upper, resolution)
    occ = occupancy_grid(points, lo, hi, res, fill)
    spacing = [(h - l) / (r - 1) for l, h, r in zip(lo, hi, res, strict=True)]
    values = signed_distance_from_occupancy(occ, spacing)
    return GridSDF(torch.from_numpy(values).to(dtype=dtype, device=device), lo, hi)


def point_cloud_sdf_from_file(
    path: str | os.PathLike,
    lower: Sequence[float],
    upper: Sequence[float],
    resolution: int | Sequence[int] = 128,
    *,
    scale: float = 1.0,
    fill: str = "columns",
    dtype: torch.dtype = torch.float64,
    device=None,
) -> GridSDF:
    """`point_cloud_sdf` of a file (`load_point_cloud`), cached within the process.

    The cache key holds the absolute path, the file's modification time and size, the grid,
    scale, fill, dtype and device, so an edited file is read again.
    """
    p = Path(path)
    _check_path(p, "point-cloud")
    lo, hi, res = _grid(lower, upper, resolution)

    def build() -> GridSDF:
        pts = load_point_cloud(p, scale=scale)
        try:
            return point_cloud_sdf(pts, lo, hi, res, fill=fill, dtype=dtype, device=device)
        except UserInputError as e:
            raise UserInputError(f"{p}: {e}") from None

    return cached_by_file(_CACHE, p, (lo, hi, res, float(scale), fill, dtype, str(device)), build)


def cached_by_file(cache: OrderedDict, path: Path, extra: tuple, build):
    """Small LRU of grids built from a file: keyed by the absolute path, the file's
    modification time and size (an edited file is read again) and `extra`."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, *extra)
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = build()
    cache[key] = value
    while len(cache) > _CACHE_SIZE:
        cache.popitem(last=False)
    return value


def clear_cache() -> None:
    """Forget the grids cached by `point_cloud_sdf_from_file`."""
    _CACHE.clear()
