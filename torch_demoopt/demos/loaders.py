"""Load recorded demonstrations from .npz and .csv files into time-normalised `Demonstrations`.

Every loader reads ragged demos of shape ``(L_k, D)`` (plus optional time stamps), checks them
and resamples them onto T equally spaced phases (`resample_to_phase`, the time normalisation
before the demonstrations' Gaussian d(x; Theta_D) of thesis eq. 3.1). Units are kept as
recorded; a loader only labels them.

File formats
------------
``.npz`` (`load_npz`), one of:

(a) one array per demo, ``(L_k, D)`` or ``(L_k,)`` (D = 1); demos are ordered by the natural
    order of their keys (``demo_2`` before ``demo_10``). An array named ``t_<key>`` of shape
    ``(L_k,)`` holds the time stamps of demo ``<key>``.
(b) one array ``positions`` of shape ``(K, L, D)``, optionally ``times`` of shape ``(K, L)``
    or ``(L,)``.

In both, optional string entries ``units`` (0-d) and ``dof_names`` (``(D,)``) label the data.
``np.savez(path, positions=x, times=t, units="mm", dof_names=["x", "y"])`` writes (b).

``.csv`` (`load_csv`): comma, semicolon, tab or whitespace separated (detected from the first
data line); blank lines and lines starting with ``#`` are skipped. Either one file per demo or
one file with a demo-id column. The first line is a header if any of its fields is not a
number. With a header: the id column is ``demo`` or ``demo_id`` (or `id_column`), the time
column ``t`` or ``time`` (or `time_column`), every other column with numbers is a DoF (named
by the header) and columns without any number (labels, trailing separators) are ignored.
Without a header every column is a DoF unless `id_column` / `time_column` name it by index.
"""

from __future__ import annotations

import glob as _glob
import os
import re
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from torch_demoopt.demos.demonstrations import (
    Demonstrations,
    _check_points,
    check_demo,
    default_dof_names,
    resample_to_phase,
)
from torch_demoopt.errors import UserInputError

__all__ = ["load_csv", "load_demos", "load_npz", "SUPPORTED_FORMATS"]

PathLike = str | os.PathLike

SUPPORTED_FORMATS = (
    ".npz file, .csv file, list or glob of .csv files, directory of .csv files, or 'lasa:<shape>'"
)

_ID_NAMES = ("demo", "demo_id")
_TIME_NAMES = ("t", "time")
_NPZ_META = ("units", "dof_names")


def _natural_key(s: str) -> list:
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", s)]


def _check_file(path: Path) -> None:
    if not path.exists():
        raise UserInputError(f"{path}: file not found; check the path (cwd is {os.getcwd()}).")
    if path.is_dir():
        raise UserInputError(f"{path}: is a directory, expected a file.")
    if path.stat().st_size == 0:
        raise UserInputError(f"{path}: file is empty; it contains no demonstrations.")


def _finish(
    demos: list[torch.Tensor],
    times: list[torch.Tensor | None],
    names: list[str],
    points: int,
    dtype: torch.dtype,
    source: str,
    dof_names: list[str] | None,
    units: str,
) -> Demonstrations:
    """Shared checks (count, equal D) with file/demo names, then resampling."""
    if len(demos) < 2:
        found = f" ({names[0]})" if names else ""
        raise UserInputError(
            f"{source}: found {len(demos)} demonstration(s){found}; at least 2 are needed to "
            f"estimate a distribution. Add demos (more files, more arrays, or a demo-id column)."
        )
    D0 = demos[0].shape[1]
    for x, n in zip(demos, names, strict=True):
        if x.shape[1] != D0:
            raise UserInputError(
                f"{n}: has D = {x.shape[1]} degrees of freedom but {names[0]} has D = {D0}; "
                f"all demos need the same DoFs."
            )
    if dof_names is not None and len(dof_names) != D0:
        raise UserInputError(
            f"{source}: {len(dof_names)} dof_names {list(dof_names)} for D = {D0} columns."
        )
    x = resample_to_phase([d.to(dtype) for d in demos], points, times, names=names)
    return Demonstrations(
        positions=x,
        names=names,
        dof_names=list(dof_names) if dof_names is not None else default_dof_names(D0),
        units=units,
        source=source,
    )


# ----------------------------------------------------------------------------------- npz


def _npz_numeric(arr: np.ndarray, label: str) -> torch.Tensor:
    if arr.dtype.kind not in "biuf":
        raise UserInputError(
            f"{label}: values of type {arr.dtype} cannot be read as numbers; store float arrays."
        )
    return torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float64))


def _npz_string(arr: np.ndarray, label: str) -> np.ndarray:
    if arr.dtype.kind not in "US":
        raise UserInputError(f"{label}: expected a string entry, got dtype {arr.dtype}.")
    return arr.astype(str)


def load_npz(
    path: PathLike,
    points: int,
    *,
    dtype: torch.dtype = torch.float64,
    units: str | None = None,
) -> Demonstrations:
    """Load demonstrations from a NumPy ``.npz`` archive (formats in the module docstring).

    Args:
        path: the ``.npz`` file.
        points: T, time steps after resampling (>= 2).
        dtype: floating dtype of the returned positions.
        units: unit label of the positions; None takes the file's ``units`` entry, else
            ``"a.u."``.

    Returns:
        `Demonstrations` with positions ``(K, T, D)`` [units], names ``"<file>:<key>"`` for
        format (a) and ``"<file>:demo_<k>"`` for format (b).

    Raises:
        UserInputError: missing, empty or unreadable file, non-numeric or non-finite values,
            wrong shapes, fewer than 2 demos, differing D, demos of fewer than 2 samples,
            non-increasing time stamps.
    """
    points = _check_points(points)
    path = Path(path)
    _check_file(path)
    fname = path.name
    with open(path, "rb") as fh:
        magic = fh.read(6)
    if magic == b"\x93NUMPY":
        raise UserInputError(
            f"{path}: is a single .npy array, not an .npz archive; save it with "
            f"np.savez(path, positions=x) (x of shape (K, L, D))."
        )
    if not magic.startswith(b"PK"):
        raise UserInputError(
            f"{path}: not an .npz archive (no zip header); write it with np.savez or "
            f"np.savez_compressed."
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError) as e:
        raise UserInputError(f"{path}: cannot read as .npz archive ({e}).") from e
    except ValueError as e:
        # np.load refuses object (pickled) arrays when allow_pickle=False.
        raise UserInputError(
            f"{path}: cannot read ({e}); store plain numeric arrays (no Python objects)."
        ) from e
    if not arrays:
        raise UserInputError(f"{path}: archive is empty; it contains no demonstrations.")

    file_units = None
    if "units" in arrays:
        u = _npz_string(arrays.pop("units"), f"{fname}:units")
        file_units = str(u.reshape(-1)[0]) if u.size else None
    dof_names = None
    if "dof_names" in arrays:
        dof = _npz_string(arrays.pop("dof_names"), f"{fname}:dof_names")
        dof_names = [str(n) for n in dof.reshape(-1)]

    demos: list[torch.Tensor] = []
    times: list[torch.Tensor | None] = []
    names: list[str] = []
    if "positions" in arrays:
        extra = sorted(set(arrays) - {"positions", "times"})
        if extra:
            raise UserInputError(
                f"{path}: has a 'positions' array and also {extra}; use either one 'positions' "
                f"array (K, L, D) with optional 'times', or one array per demo."
            )
        pos = _npz_numeric(arrays["positions"], f"{fname}:positions")
        if pos.ndim != 3:
            raise UserInputError(
                f"{fname}:positions has shape {tuple(pos.shape)}; expected (K, L, D) "
                f"(for 1-D demos save shape (K, L, 1))."
            )
        K, L, _ = pos.shape
        t_all = None
        if "times" in arrays:
            t_all = _npz_numeric(arrays["times"], f"{fname}:times")
            if t_all.shape == (L,):
                t_all = t_all.expand(K, L)
            elif t_all.shape != (K, L):
                raise UserInputError(
                    f"{fname}:times has shape {tuple(t_all.shape)}; expected (K, L) = {(K, L)} "
                    f"or (L,) = {(L,)} to match positions {tuple(pos.shape)}."
                )
        for k in range(K):
            names.append(f"{fname}:demo_{k}")
            demos.append(pos[k])
            times.append(None if t_all is None else t_all[k])
    else:
        keys = sorted((k for k in arrays if not k.startswith("t_")), key=_natural_key)
        orphans = sorted(k for k in arrays if k.startswith("t_") and k[2:] not in keys)
        if orphans:
            raise UserInputError(
                f"{path}: time arrays {orphans} have no matching demo array "
                f"('t_<key>' holds the times of array '<key>')."
            )
        for key in keys:
            label = f"{fname}:{key}"
            x = _npz_numeric(arrays[key], label)
            if x.ndim == 1:
                x = x[:, None]
            if x.ndim != 2:
                raise UserInputError(
                    f"{label}: has shape {tuple(x.shape)}; expected (L, D) or (L,) per demo, "
                    f"or one 'positions' array (K, L, D)."
                )
            t = None
            if f"t_{key}" in arrays:
                t = _npz_numeric(arrays[f"t_{key}"], f"{fname}:t_{key}")
                if t.ndim != 1:
                    raise UserInputError(
                        f"{fname}:t_{key}: has shape {tuple(t.shape)}; expected ({x.shape[0]},)."
                    )
            names.append(label)
            demos.append(x)
            times.append(t)

    for x, t, n in zip(demos, times, names, strict=True):
        check_demo(x, t, n)
    if units is None:
        units = file_units or "a.u."
    return _finish(demos, times, names, points, dtype, str(path), dof_names, units)


# ----------------------------------------------------------------------------------- csv


def _parse_float(s: str) -> float | None:
    try:
        return float(s)
    except ValueError:
        return None


def _split_lines(path: Path) -> tuple[list[int], list[list[str]]]:
    """(line numbers, fields) of the non-blank, non-comment lines of a delimited text file."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise UserInputError(f"{path}: not a text file ({e}); expected a .csv table.") from e
    raw = [
        (i + 1, line)
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not raw:
        raise UserInputError(f"{path}: file is empty (no data lines); it contains no demos.")
    first = raw[-1][1] if len(raw) == 1 else raw[1][1]  # a data line, not the header
    # Semicolon and tab first: files separated by them may use decimal commas.
    for delim in ("\t", ";", ","):
        if delim in first:
            return [n for n, _ in raw], [[f.strip() for f in ln.split(delim)] for _, ln in raw]
    return [n for n, _ in raw], [ln.split() for _, ln in raw]


def _find_column(
    spec: str | int | None,
    defaults: tuple[str, ...],
    header: list[str] | None,
    ncols: int,
    what: str,
    path: Path,
) -> int | None:
    if spec is None:
        if header is None:
            return None
        lower = [h.lower() for h in header]
        for d in defaults:
            if d in lower:
                return lower.index(d)
        return None
    if isinstance(spec, int) and not isinstance(spec, bool):
        if not -ncols <= spec < ncols:
            raise UserInputError(f"{path}: {what} index {spec} out of range for {ncols} columns.")
        return spec % ncols
    if header is None:
        raise UserInputError(
            f"{path}: {what} {spec!r} given by name but the file has no header line; give a "
            f"column index instead."
        )
    if spec not in header:
        raise UserInputError(f"{path}: {what} {spec!r} not found; columns are {header}.")
    return header.index(spec)


def _read_csv_file(
    path: Path,
    id_column: str | int | None,
    time_column: str | int | None,
) -> tuple[list[torch.Tensor], list[torch.Tensor | None], list[str], list[str] | None]:
    """Demos of one csv file: (positions (L_k, D) list, times list, names, DoF names | None)."""
    _check_file(path)
    fname = path.name
    line_no, rows = _split_lines(path)
    header = None
    # The first line is a header if a field is text -- except in an id column given by index,
    # whose ids may be text in a header-less file.
    id_idx = id_column if isinstance(id_column, int) and not isinstance(id_column, bool) else None
    first = [f for c, f in enumerate(rows[0]) if id_idx is None or c != id_idx % len(rows[0])]
    if any(f and _parse_float(f) is None for f in first):
        header, line_no, rows = rows[0], line_no[1:], rows[1:]
        if not rows:
            raise UserInputError(f"{path}: has a header line but no data lines.")
    ncols = len(header) if header is not None else len(rows[0])
    ref = "the header" if header is not None else f"line {line_no[0]}"
    for n, r in zip(line_no, rows, strict=True):
        if len(r) != ncols:
            raise UserInputError(
                f"{path}: line {n} has {len(r)} fields but {ref} has {ncols}; every line needs "
                f"the same number of columns."
            )

    id_col = _find_column(id_column, _ID_NAMES, header, ncols, "id_column", path)
    t_col = _find_column(time_column, _TIME_NAMES, header, ncols, "time_column", path)
    if id_col is not None and id_col == t_col:
        raise UserInputError(f"{path}: id_column and time_column are the same column.")

    id_name = None if id_col is None else (header[id_col] if header is not None else "demo")

    def colname(c: int) -> str:
        return repr(header[c]) if header is not None else str(c)

    cols = [c for c in range(ncols) if c not in (id_col, t_col)]
    # A trailing separator makes an all-empty column: never a DoF.
    cols = [c for c in cols if any(r[c] for r in rows)]
    if header is not None:
        # A header file may carry text columns (labels): skip columns without a single
        # number; a typo in a numeric column is still an error below.
        cols = [c for c in cols if any(_parse_float(r[c]) is not None for r in rows)]
    if not cols:
        raise UserInputError(f"{path}: no numeric position columns found (header: {header}).")

    values = np.empty((len(rows), len(cols) + 1), dtype=np.float64)
    for i, (n, r) in enumerate(zip(line_no, rows, strict=True)):
        for j, c in enumerate(cols + ([t_col] if t_col is not None else [])):
            v = _parse_float(r[c])
            if v is None:
                where = fname if id_col is None else f"{fname}:{id_name}={r[id_col]}"
                raise UserInputError(
                    f"{where}: line {n}, column {colname(c)}: cannot parse {r[c]!r} as a number."
                )
            values[i, j] = v

    if id_col is None:
        groups = {None: list(range(len(rows)))}
    else:
        groups = {}
        for i, r in enumerate(rows):
            groups.setdefault(r[id_col], []).append(i)

    demos, times, names = [], [], []
    for gid, idx in groups.items():
        label = fname if gid is None else f"{fname}:{id_name}={gid}"
        v = torch.from_numpy(values[idx])
        x = v[:, : len(cols)]
        t = v[:, len(cols)] if t_col is not None else None
        lines = [line_no[i] for i in idx]
        check_demo(x, t, label, row=lambda r, lines=lines: f"line {lines[r]}")
        demos.append(x)
        times.append(t)
        names.append(label)
    dof = [header[c] for c in cols] if header is not None else None
    return demos, times, names, dof


def _csv_paths(path_or_paths: PathLike | Sequence[PathLike]) -> tuple[list[Path], str]:
    if isinstance(path_or_paths, (str, os.PathLike)):
        p = str(path_or_paths)
        if os.path.isdir(p):
            files = sorted(Path(p).glob("*.csv"), key=lambda q: _natural_key(q.name))
            if not files:
                raise UserInputError(f"{p}: directory contains no *.csv files.")
            return files, p
        if _glob.has_magic(p):
            files = sorted((Path(q) for q in _glob.glob(p)), key=lambda q: _natural_key(str(q)))
            if not files:
                raise UserInputError(f"{p}: no files match this pattern.")
            return files, p
        return [Path(p)], p
    files = [Path(q) for q in path_or_paths]
    if not files:
        raise UserInputError("load_csv: got an empty list of files.")
    return files, ",".join(str(f) for f in files)


def load_csv(
    path_or_paths: PathLike | Sequence[PathLike],
    points: int,
    id_column: str | int | None = None,
    time_column: str | int | None = None,
    *,
    dtype: torch.dtype = torch.float64,
    units: str = "a.u.",
) -> Demonstrations:
    """Load demonstrations from csv files (format in the module docstring).

    Args:
        path_or_paths: one file, a list of files, a glob (``"demos/*.csv"``) or a directory
            (its ``*.csv`` in natural order). A file without id column is one demo.
        points: T, time steps after resampling (>= 2).
        id_column: column (header name or 0-based index) holding a demo id; None detects
            ``demo`` / ``demo_id``. Rows are grouped by id in order of first appearance.
        time_column: column of time stamps [any unit]; None detects ``t`` / ``time``; without
            one the phase is uniform by row.
        dtype: floating dtype of the returned positions.
        units: unit label of the positions (not converted).

    Returns:
        `Demonstrations` with positions ``(K, T, D)`` [units], names ``"<file>"`` or
        ``"<file>:<id column>=<id>"``, DoF names from the header.

    Raises:
        UserInputError: missing or empty file, unparsable values (file, demo and line named),
            non-finite values, fewer than 2 demos, differing D or DoF names, a demo with
            fewer than 2 samples, non-increasing time stamps.
    """
    points = _check_points(points)
    files, source = _csv_paths(path_or_paths)
    demos, times, names = [], [], []
    dof_names, dof_from = None, None
    for f in files:
        d, t, n, dof = _read_csv_file(f, id_column, time_column)
        if dof is not None:
            if dof_names is not None and dof != dof_names:
                raise UserInputError(
                    f"{f}: position columns {dof} differ from {dof_names} in {dof_from}; use "
                    f"the same columns in every file."
                )
            dof_names, dof_from = dof, f.name
        demos += d
        times += t
        names += n
    return _finish(demos, times, names, points, dtype, source, dof_names, units)


# ------------------------------------------------------------------------------ dispatch


def load_demos(path: PathLike | Sequence[PathLike], points: int, **kw) -> Demonstrations:
    """Load demonstrations, choosing the loader from the path.

    Args:
        path: a ``.npz`` file (`load_npz`), a ``.csv`` file, glob of csv files or directory
            (`load_csv`), a list of csv files, or ``"lasa:<shape>"`` (`load_lasa`).
        points: T, time steps after resampling (>= 2).
        **kw: passed on to the chosen loader (``dtype``, ``units``, ``id_column``, ...).

    Raises:
        UserInputError: an unsupported path (the message lists the supported ones) and every
            error of the chosen loader.
    """
    if not isinstance(path, (str, os.PathLike)):
        return load_csv(path, points, **kw)
    p = os.path.expanduser(str(path))  # "~/demos.npz", as the scene and init paths
    if p.startswith("lasa:"):
        from torch_demoopt.demos.lasa import load_lasa

        return load_lasa(p[len("lasa:") :], points, **kw)
    if os.path.isdir(p):
        return load_csv(p, points, **kw)
    suffix = Path(p).suffix.lower()
    if suffix == ".npz":
        return load_npz(p, points, **kw)
    if suffix == ".csv":
        return load_csv(p, points, **kw)
    if not os.path.exists(p) and not _glob.has_magic(p) and suffix == "":
        raise UserInputError(f"{p}: no such file or directory; supported: {SUPPORTED_FORMATS}.")
    raise UserInputError(
        f"{p}: unsupported demonstration format {suffix or '(no suffix)'!r}; supported: "
        f"{SUPPORTED_FORMATS}."
    )
