"""Load motion-capture recordings of one marker (e.g. OptiTrack at 120 Hz) as demonstrations.

The seed records its pick-and-place demonstrations with an OptiTrack marker on the human
wrist (section 4.3.1, Fig. 4.5): per take, time stamps and the x, y, z position of the
marker. This loader reads such recordings from delimited text and time-normalises them
onto T phases like every other loader (`resample_to_phase`, by the recorded time stamps,
so an uneven frame rate or dropped frames do not distort the phase).

File layout (comma, semicolon, tab or whitespace separated; ``#`` lines and blank lines
are skipped, as in `demos.loaders`):

* a header line naming the columns. The time column is ``t``, ``time``, ``time (seconds)``,
  ``time_s``, ``time [s]`` or ``timestamp`` (any case), or `time_column`; without one, a
  ``frame`` column divided by `rate` [Hz] gives the times. The position columns are ``x,
  y, z`` or, with ``marker="wrist"``, ``wrist_x, wrist_y, wrist_z`` (also ``wrist.x``,
  ``wrist:X``, ``wrist x``, ``wristX``). Other columns are ignored.
* or no header and exactly four numeric columns ``t, x, y, z``.

One file is one recording, unless it has a ``demo`` / ``demo_id`` column, whose values
then split it into recordings. Missing samples (empty fields, ``nan``; a marker occluded
for a few frames) are an error naming the file and line, or with ``fill_gaps=True`` are
linearly interpolated in time when they lie between valid samples.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence

import numpy as np
import torch

from torch_demoopt.demos.demonstrations import Demonstrations, _check_points, check_demo
from torch_demoopt.demos.loaders import _check_file, _csv_paths, _finish, _split_lines
from torch_demoopt.errors import UserInputError

__all__ = ["load_mocap"]

_TIME_NAMES = ("t", "time", "time (seconds)", "time_s", "time [s]", "time(s)", "timestamp")
_FRAME_NAMES = ("frame", "frame_id", "frame id", "frame number")
_ID_NAMES = ("demo", "demo_id")
_AXES = ("x", "y", "z")


def _value(s: str) -> float | None:
    """Float of a field; NaN for a missing sample (empty, nan, NaN); None if not a number."""
    if s.strip() == "":
        return math.nan
    try:
        return float(s)
    except ValueError:
        return None


def _axis_columns(header: list[str], marker: str | None, path) -> list[int]:
    low = [h.strip().lower() for h in header]
    if marker is None:
        found = [low.index(a) if a in low else None for a in _AXES]
        if None in found:
            raise UserInputError(
                f"{path}: no columns x, y, z (columns are {header}); name the marker with "
                "marker=<name> (task.marker) to read <name>_x, <name>_y, <name>_z."
            )
        return found
    m = re.escape(marker.strip().lower())
    cols = []
    for a in _AXES:
        pat = re.compile(rf"^{m}\s*[_.:\s]?\s*{a}$")
        hits = [i for i, h in enumerate(low) if pat.match(h)]
        if len(hits) != 1:
            what = "no" if not hits else "several"
            raise UserInputError(
                f"{path}: {what} column for marker {marker!r} axis {a} (expected e.g. "
                f"{marker}_{a}); columns are {header}."
            )
        cols.append(hits[0])
    return cols


def _named(header: list[str], spec: str | int | None, names: tuple[str, ...], what: str, path):
    if spec is None:
        low = [h.strip().lower() for h in header]
        for n in names:
            if n in low:
                return low.index(n)
        return None
    if isinstance(spec, int) and not isinstance(spec, bool):
        if not -len(header) <= spec < len(header):
            raise UserInputError(
                f"{path}: {what} index {spec} out of range for {len(header)} columns."
            )
        return spec % len(header)
    if spec not in header:
        raise UserInputError(f"{path}: {what} {spec!r} not found; columns are {header}.")
    return header.index(spec)


def _interpolate_gaps(x: np.ndarray, t: np.ndarray, label: str, lines: list[int]) -> np.ndarray:
    x = x.copy()
    for d in range(x.shape[1]):
        bad = np.isnan(x[:, d])
        if not bad.any():
            continue
        good = np.flatnonzero(~bad)
        first, last = (good[0], good[-1]) if good.size else (None, None)
        if first is None or bad[:first].any() or bad[last + 1 :].any():
            r = int(np.flatnonzero(bad)[0])
            raise UserInputError(
                f"{label}: line {lines[r]}, axis {_AXES[d]}: missing sample at the start or end "
                "of the recording; gaps can only be filled between valid samples (trim the take)."
            )
        x[bad, d] = np.interp(t[bad], t[good], x[good, d])
    return x


def _read(
    path,
    marker: str | None,
    time_column: str | int | None,
    rate: float | None,
    fill_gaps: bool,
) -> tuple[list[torch.Tensor], list[torch.Tensor], list[str]]:
    _check_file(path)
    fname = path.name
    line_no, rows = _split_lines(path)
    has_header = any(_value(f) is None for f in rows[0])
    if has_header:
        header, line_no, rows = rows[0], line_no[1:], rows[1:]
        if not rows:
            raise UserInputError(f"{path}: has a header line but no data lines.")
        axis_cols = _axis_columns(header, marker, path)
        t_col = _named(header, time_column, _TIME_NAMES, "time_column", path)
        f_col = None if t_col is not None else _named(header, None, _FRAME_NAMES, "frame", path)
        id_col = _named(header, None, _ID_NAMES, "id column", path)
        if t_col is None and f_col is None:
            raise UserInputError(
                f"{path}: no time column (looked for {list(_TIME_NAMES)}) and no frame column; "
                f"columns are {header}. Name it with time_column=..."
            )
        if f_col is not None and not (rate is not None and math.isfinite(rate) and rate > 0):
            raise UserInputError(
                f"{path}: has a frame column but no time column; give the capture rate [Hz] "
                "(rate=120 / task.rate) to time the frames."
            )
        ncols = len(header)
    else:
        if marker is not None or time_column is not None:
            raise UserInputError(
                f"{path}: has no header line, so marker/time_column cannot name columns."
            )
        ncols = len(rows[0])
        if ncols != 4:
            raise UserInputError(
                f"{path}: a file without header must have exactly 4 columns t, x, y, z; line "
                f"{line_no[0]} has {ncols}. Add a header naming the columns."
            )
        header = ["t", "x", "y", "z"]
        axis_cols, t_col, f_col, id_col = [1, 2, 3], 0, None, None

    for n, r in zip(line_no, rows, strict=True):
        if len(r) != ncols:
            raise UserInputError(
                f"{path}: line {n} has {len(r)} fields but the header has {ncols}; every line "
                "needs the same number of columns."
            )
    tcol = t_col if t_col is not None else f_col
    cols = [*axis_cols, tcol]
    values = np.empty((len(rows), 4), dtype=np.float64)
    for i, (n, r) in enumerate(zip(line_no, rows, strict=True)):
        for j, c in enumerate(cols):
            v = _value(r[c])
            if v is None:
                raise UserInputError(
                    f"{fname}: line {n}, column {header[c]!r}: cannot parse {r[c]!r} as a number."
                )
            values[i, j] = v
    if tcol == f_col:
        values[:, 3] = values[:, 3] / float(rate)

    if id_col is None:
        groups = {None: list(range(len(rows)))}
    else:
        groups: dict = {}
        for i, r in enumerate(rows):
            groups.setdefault(r[id_col], []).append(i)
    demos, times, names = [], [], []
    for gid, idx in groups.items():
        label = fname if gid is None else f"{fname}:{header[id_col]}={gid}"
        lines = [line_no[i] for i in idx]
        v = values[idx]
        x, t = v[:, :3], v[:, 3]
        if np.isnan(t).any():
            r = int(np.flatnonzero(np.isnan(t))[0])
            raise UserInputError(f"{label}: line {lines[r]}: the time stamp is missing.")
        if np.isnan(x).any():
            if not fill_gaps:
                r, d = (int(a[0]) for a in np.nonzero(np.isnan(x)))
                raise UserInputError(
                    f"{label}: line {lines[r]}, axis {_AXES[d]}: missing sample (marker "
                    "dropout); fill it, trim the take, or load with fill_gaps=True to "
                    "interpolate gaps between valid samples."
                )
            order_ok = np.all(np.diff(t) > 0)
            if order_ok:
                x = _interpolate_gaps(x, t, label, lines)
        xt, tt = torch.from_numpy(x), torch.from_numpy(t)
        check_demo(xt, tt, label, row=lambda r, lines=lines: f"line {lines[r]}")
        demos.append(xt)
        times.append(tt)
        names.append(label)
    return demos, times, names


def load_mocap(
    path_or_paths: str | os.PathLike | Sequence[str | os.PathLike],
    points: int,
    *,
    marker: str | None = None,
    time_column: str | int | None = None,
    rate: float | None = 120.0,
    scale: float = 1.0,
    units: str = "m",
    fill_gaps: bool = False,
    dtype: torch.dtype = torch.float64,
) -> Demonstrations:
    """Load marker recordings (format in the module docstring) as time-normalised demos.

    Args:
        path_or_paths: a file, a list of files, a glob (``"takes/*.csv"``) or a directory
            of ``*.csv`` files (natural order).
        points: T, time steps after time normalisation (>= 2).
        marker: name of the marker whose ``<marker>_x/_y/_z`` columns hold the positions;
            None reads columns ``x, y, z``.
        time_column: time column (header name or index) [s]; None detects it.
        rate: capture rate [Hz], used only to time a ``frame`` column.
        scale: multiplies the positions into `units` (0.001 for a file in mm and units m).
        units: unit label of the returned positions.
        fill_gaps: interpolate missing samples between valid ones instead of failing.
        dtype: floating dtype of the positions.

    Returns:
        `Demonstrations` (K, T, 3) [units], DoF names x, y, z, one demo per recording.

    Raises:
        UserInputError: missing or empty file, no time or position columns, unparsable or
            missing values (file and line named), fewer than 2 recordings or samples,
            non-increasing time stamps, bad scale or rate.
    """
    points = _check_points(points)
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise UserInputError(f"mocap scale={scale!r} must be a positive number.")
    files, source = _csv_paths(path_or_paths)
    demos, times, names = [], [], []
    for f in files:
        d, t, n = _read(f, marker, time_column, rate, fill_gaps)
        demos += [x * float(scale) for x in d]
        times += t
        names += n
    return _finish(demos, times, names, points, dtype, source, ["x", "y", "z"], units)
