"""Reading a Hydra multirun: every job's overrides and metrics as one table, CSV and plots.

Implements no equation of the seed: it reads what ``experiments/optimize.py -m`` writes
(docs/launchers.md) so that a sweep over the window size (seed Figs. 3.11, 3.16) or B is
read at a glance. Used by ``experiments/summarize.py`` and importable from notebooks::

    from torch_demoopt.sweeps import collect_runs, write_csv, plot_sweep
    rows = collect_runs("outputs/multirun/2026-12-12/11-28-23")
    write_csv(rows, "summary.csv")
    plot_sweep(rows, "window.size", "variance_ratio_far", hue="optimizer.B", path="w.png")

A *job folder* is a folder under the sweep folder that holds ``.hydra/overrides.yaml``
(Hydra writes it when the job starts) and ``metrics.json`` (optimize.py writes it last,
atomically: a job folder with it is a complete run). Folders with only one of the two are
incomplete jobs: they are skipped with a warning that names them. Hidden folders
(``.hydra``, ``.submitit``) are not searched. The sweep folder itself counts as a job when
it is one, so a single run folder (outputs/<date>/<time>) reads as a one-row table.

One row per job, as a plain dict, columns in this order:

- ``job``: the job folder's path relative to the sweep folder (``0_window.size=3``).
- every override of the job (``.hydra/overrides.yaml``), key -> value, the value read as a
  YAML scalar (``3`` -> int, ``0.1`` and ``1e-3`` -> float, ``false`` -> bool, ``null`` ->
  None, anything else -> str); a list or dict value (``scene.obstacles=[...]``) stays its
  text. Leading ``+``/``++`` of an override key are dropped.
- every scalar of ``metrics.json`` (numbers, bools, strings, null), nested dicts flattened
  with dots (``conditioned.box_4.goal_error``); lists (``warnings``) are left out. A metric
  named like an override (or ``job``) becomes ``metrics.<name>``, so neither is lost.

All rows share the same columns (None where a job lacks one), overrides first (in order of
first appearance over the jobs), then metrics, so ``pandas.DataFrame(rows)`` works as is.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import yaml

from torch_demoopt.errors import UserInputError

__all__ = [
    "DEFAULT_METRICS",
    "SweepRows",
    "collect_runs",
    "columns",
    "check_column",
    "swept_keys",
    "write_csv",
    "plot_sweep",
]

# the metrics a sweep is read by (seed Figs. 3.11/3.16: window size vs variance kept)
DEFAULT_METRICS = ("collision_free_rate", "kl_to_demos", "variance_ratio_far")

OVERRIDES = Path(".hydra") / "overrides.yaml"
METRICS = "metrics.json"
ERROR_FILE = "error.txt"  # a failed job's "<exit code> <message>" (cli.run_guarded)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _scalar(text: str):
    """An override value read as a YAML scalar; lists, dicts, dates and bad YAML stay text."""
    if not text.strip():
        return ""  # Hydra reads `key=` as the empty string
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str) and _NUMBER.fullmatch(text.strip()):
        # YAML 1.1 (PyYAML) reads 1e-3 as a string; Hydra's own grammar reads it as a float
        return float(text)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return text


def _parse_overrides(path: Path) -> dict:
    try:
        items = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise UserInputError(f"{path} is not valid YAML ({e}); Hydra writes a list there.") from e
    if items is None:
        items = []
    if not isinstance(items, list):
        raise UserInputError(f"{path} should hold a list of 'key=value' overrides.")
    out: dict = {}
    for item in items:
        item = str(item)
        key, sep, value = item.partition("=")
        key = key.lstrip("+")
        out[key] = _scalar(value) if sep else None
    return out


def _flatten(data: dict, prefix: str = "") -> dict:
    out: dict = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{name}."))
        elif value is None or isinstance(value, (bool, int, float, str)):
            out[name] = value
    return out


def _job_order(name: str) -> tuple:
    head = name.split("/", 1)[0].split("_", 1)[0]
    return (int(head), name) if head.isdigit() else (math.inf, name)


def _find_jobs(root: Path) -> list[Path]:
    """Folders under `root` (itself included) holding overrides.yaml or metrics.json."""
    jobs = []
    for here, dirs, files in os.walk(root):
        here_p = Path(here)
        if (here_p / OVERRIDES).is_file() or METRICS in files:
            jobs.append(here_p)
            dirs[:] = []  # a job folder holds no further jobs
        else:
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
    return jobs


def collect_runs(sweep_dir: str | os.PathLike) -> list[dict]:
    """One row per complete job of a Hydra multirun (module docstring).

    Args:
        sweep_dir: the sweep folder (``outputs/multirun/<date>/<time>`` or the
            ``hydra.sweep.dir`` given), or a single run folder.
    Returns:
        list of dicts, one per complete job sorted by job number, all with the same keys:
        ``job``, the overrides, then the scalar metrics.
    Raises:
        UserInputError: the folder is missing, holds no job folder, or no complete one.
    Warns:
        UserWarning naming every incomplete job folder (skipped).
    """
    root = Path(sweep_dir)
    if not root.is_dir():
        what = "is a file, not a folder" if root.exists() else "does not exist"
        raise UserInputError(
            f"sweep folder {str(root)!r} {what}; pass the folder of a multirun, "
            "e.g. outputs/multirun/<date>/<time> (or the hydra.sweep.dir you gave)."
        )
    jobs = sorted(_find_jobs(root), key=lambda p: _job_order(_name(p, root)))
    if not jobs:
        raise UserInputError(
            f"no job folders under {str(root)!r}: a job folder holds {OVERRIDES.as_posix()} "
            f"and {METRICS}. Is this the folder of a multirun "
            "(outputs/multirun/<date>/<time>), and did its jobs start?"
        )

    raw: list[tuple[str, dict, dict]] = []
    incomplete: list[str] = []
    for job in jobs:
        name = _name(job, root)
        missing = [p for p in (OVERRIDES.as_posix(), METRICS) if not (job / p).is_file()]
        if (job / ERROR_FILE).is_file():  # the job failed; the sweep went on (cli.run_guarded)
            why = (job / ERROR_FILE).read_text(errors="replace").strip().split(" ", 1)[-1]
            incomplete.append(f"{name} (failed: {why})")
            continue
        if missing:
            incomplete.append(f"{name} (no {' and no '.join(missing)})")
            continue
        try:
            metrics = json.loads((job / METRICS).read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            incomplete.append(f"{name} (unreadable {METRICS}: {e})")
            continue
        if not isinstance(metrics, dict):
            incomplete.append(f"{name} ({METRICS} is not a JSON object)")
            continue
        metrics.pop("units", None)  # the metrics' units, not values (metrics.json "units")
        raw.append((name, _parse_overrides(job / OVERRIDES), _flatten(metrics)))

    if incomplete:
        warnings.warn(
            f"skipped {len(incomplete)} incomplete job folder(s) under {root}: "
            + "; ".join(incomplete),
            UserWarning,
            stacklevel=2,
        )
    if not raw:
        raise UserInputError(
            f"no complete job under {str(root)!r} ({len(jobs)} job folder(s), none with both "
            f"{OVERRIDES.as_posix()} and {METRICS}); wait for the sweep to finish or rerun it."
        )

    override_cols = _union(o for _, o, _ in raw)
    taken = {"job", *override_cols}
    # a metric named like an override (or "job") keeps both: the metric gets a prefix
    metric_cols = {c: f"metrics.{c}" if c in taken else c for c in _union(m for _, _, m in raw)}
    rows = SweepRows(override_cols, list(metric_cols.values()))
    for name, overrides, metrics in raw:
        row = {"job": name}
        row.update({c: overrides.get(c) for c in override_cols})
        row.update({col: metrics.get(c) for c, col in metric_cols.items()})
        rows.append(row)
    return rows


class SweepRows(list):
    """The list of rows `collect_runs` returns; also knows which columns are overrides.

    Attributes:
        override_columns: the override keys, in column order.
        metric_columns: the metric columns, in column order.
    """

    def __init__(self, override_columns: Sequence[str], metric_columns: Sequence[str]):
        super().__init__()
        self.override_columns = list(override_columns)
        self.metric_columns = list(metric_columns)


def _name(job: Path, root: Path) -> str:
    rel = job.relative_to(root).as_posix()
    return root.resolve().name if rel == "." else rel


def _union(dicts: Iterable[dict]) -> list[str]:
    seen: dict[str, None] = {}
    for d in dicts:
        for k in d:
            seen.setdefault(k, None)
    return list(seen)


def columns(rows: Sequence[dict]) -> list[str]:
    """The union of the rows' keys, in order of first appearance."""
    return _union(rows)


def check_column(rows: Sequence[dict], name: str, role: str = "column") -> None:
    """Raise a `UserInputError` listing the available columns if `name` is not one."""
    cols = columns(rows)
    if name not in cols:
        raise UserInputError(
            f"unknown {role} {name!r}; the sweep's columns are: {', '.join(cols)}."
        )


def swept_keys(rows: Sequence[dict]) -> list[str]:
    """Override columns that take more than one value over the rows (the swept keys).

    Args:
        rows: as `collect_runs` returns them (it records which columns are overrides); for
            other lists of dicts every column except ``job`` and the metrics.json keys
            (`torch_demoopt.metrics.METRIC_KEYS`, ``conditioned.*``) is a candidate.
    """
    candidates = getattr(rows, "override_columns", None)
    if candidates is None:
        from torch_demoopt.metrics import METRIC_KEYS

        candidates = [
            c
            for c in columns(rows)
            if c != "job" and c not in METRIC_KEYS and not c.startswith("conditioned.")
        ]
    return [c for c in candidates if len({_hashable(r.get(c)) for r in rows}) > 1]


def _hashable(v):
    return repr(v) if isinstance(v, (list, dict)) else v


def write_csv(rows: Sequence[dict], path: str | os.PathLike) -> Path:
    """Write the rows as CSV (atomically), columns = `columns(rows)`; None -> empty cell.

    Args:
        rows: dicts as `collect_runs` returns them (any dicts of scalars work).
        path: the CSV file; its folder is created.
    Returns:
        the path written.
    """
    from torch_demoopt.io import atomic_path

    if not rows:
        raise UserInputError("no rows to write: the sweep has no complete job.")
    path = Path(path)
    cols = columns(rows)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=cols, restval="")
            writer.writeheader()
            for r in rows:
                writer.writerow({k: "" if r.get(k) is None else r[k] for k in cols})
    return path


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def plot_sweep(
    rows: Sequence[dict],
    x: str,
    y: str,
    hue: str | None = None,
    *,
    path: str | os.PathLike,
    logy: bool | None = None,
) -> Path:
    """Line plot of column `y` against column `x`, one line per value of `hue`, as a PNG.

    Args:
        rows: dicts as `collect_runs` returns them.
        x: column on the horizontal axis; numeric values are sorted, any other values
            (strings, bools, mixed) are categories in order of first appearance.
        y: numeric column on the vertical axis; rows where it is null are left out.
        hue: column whose values get one line each (None: one line).
        path: the PNG file; its folder is created.
        logy: logarithmic y axis; None: when every y > 0 and they span more than 3
            decades (KL values do).
    Returns:
        the path written. Several rows with the same (hue, x) -- a sweep over a key not
        named here -- are drawn as points, the line goes through their mean.
    Raises:
        UserInputError: unknown column, or `y` has no numeric value.
    """
    # the Agg canvas directly, not pyplot: no display needed, a notebook's backend untouched
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from torch_demoopt.io import atomic_path

    if not rows:
        raise UserInputError("no rows to plot: the sweep has no complete job.")
    for name, role in ((x, "x column"), (y, "y column"), (hue, "hue column")):
        if name is not None:
            check_column(rows, name, role)
    pts = [r for r in rows if _is_number(r.get(y)) and r.get(x) is not None]
    if not pts:
        raise UserInputError(
            f"y column {y!r} has no numeric value in any job (values: "
            f"{sorted({repr(r.get(y)) for r in rows})}); choose a numeric metric."
        )
    numeric_x = all(_is_number(r[x]) for r in pts)
    if numeric_x:
        cats: list = []
        xval = {}
    else:
        cats = _union([{str(r[x]): None} for r in pts])
        xval = {c: i for i, c in enumerate(cats)}

    groups: dict = {}
    for r in pts:
        groups.setdefault(_hashable(r.get(hue)) if hue else None, []).append(r)
    keys = list(groups)
    if hue and all(_is_number(k) for k in keys):
        keys.sort()

    fig = Figure(figsize=(6.0, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for k in keys:
        by_x: dict = {}
        for r in groups[k]:
            xv = float(r[x]) if numeric_x else xval[str(r[x])]
            by_x.setdefault(xv, []).append(float(r[y]))
        xs = sorted(by_x)
        means = [sum(by_x[v]) / len(by_x[v]) for v in xs]
        label = f"{hue}={k}" if hue else None
        (line,) = ax.plot(xs, means, "o-", label=label)
        if any(len(v) > 1 for v in by_x.values()):
            px = [v for v in xs for _ in by_x[v]]
            py = [w for v in xs for w in by_x[v]]
            ax.plot(px, py, ".", color=line.get_color(), alpha=0.4)
    ys = [float(r[y]) for r in pts]
    if logy is None:
        logy = min(ys) > 0 and max(ys) / min(ys) > 1e3
    if logy:
        ax.set_yscale("log")
    if numeric_x:
        ax.set_xticks(sorted({float(r[x]) for r in pts}))
    else:
        labels = [c if len(c) <= 40 else c[:37] + "..." for c in cats]
        long = max(len(c) for c in labels) > 8
        ax.set_xticks(
            range(len(cats)), labels, rotation=20 if long else 0, ha="right" if long else "center"
        )
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{y} vs {x}", fontsize="medium")
    ax.grid(True, alpha=0.3)
    if hue:
        ax.legend(fontsize="small")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return path
