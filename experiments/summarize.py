"""Summarise a sweep of experiments/optimize.py: one CSV, plots, and a table on stdout.

    python experiments/optimize.py -m task=letter scene=letter_default window.size=3,11,21,41
    python experiments/summarize.py outputs/multirun/<date>/<time>
    python experiments/summarize.py outputs/multirun/<date>/<time> \
        --x window.size --y variance_ratio_far --hue optimizer.B --out summary/

Reads every complete job folder of the sweep (torch_demoopt/sweeps.py: its
``.hydra/overrides.yaml`` and ``metrics.json``) and writes into ``--out`` (default: the
sweep folder):

    summary.csv             one row per job: job, its overrides, every scalar metric
    <y>_vs_<x>.png          with --x and --y: that plot (one line per --hue value).
                            Without them: every swept override key (more than one value
                            over the jobs) against each of collision_free_rate,
                            kl_to_demos, variance_ratio_far that has a value; with --x
                            only that key, with --y only that metric. When the sweep
                            varies exactly two keys, the other one is the hue.

Incomplete jobs (no metrics.json yet) are skipped with a warning on stderr. Errors a user
can fix (missing folder, no job folders, unknown column) print one line ``error: ...`` on
stderr and exit with code 2, without a traceback (TORCH_DEMOOPT_DEBUG=1 shows it).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import warnings
from pathlib import Path

from torch_demoopt.errors import UserInputError
from torch_demoopt.sweeps import (
    DEFAULT_METRICS,
    check_column,
    collect_runs,
    plot_sweep,
    swept_keys,
    write_csv,
)

# the metrics of the table on stdout, when present
TABLE_METRICS = ("collision_free_rate", "kl_to_demos", "variance_ratio_far", "jerk_ratio")
USER_ERRORS = (UserInputError, OSError)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, like the other user errors
        print(f"error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = _Parser(
        description="Summarise a Hydra multirun of experiments/optimize.py: summary.csv, "
        "plots and a table.",
    )
    p.add_argument("sweep_dir", help="the sweep folder, e.g. outputs/multirun/<date>/<time>")
    p.add_argument("--x", help="column on the x axis (an override key, e.g. window.size)")
    p.add_argument("--y", help="column on the y axis (a metric, e.g. variance_ratio_far)")
    p.add_argument("--hue", help="column with one line per value (e.g. optimizer.B)")
    p.add_argument("--out", help="output folder (default: the sweep folder)")
    return p.parse_args(argv)


def _file_name(x: str, y: str, hue: str | None) -> str:
    name = f"{y}_vs_{x}" + (f"_by_{hue}" if hue else "")
    return re.sub(r"[^\w.=+-]+", "_", name) + ".png"


def _has_number(rows, col: str) -> bool:
    return any(
        isinstance(r.get(col), (int, float)) and not isinstance(r.get(col), bool) for r in rows
    )


def plan_plots(rows, x, y, hue) -> tuple[list[tuple[str, str, str | None]], list[str]]:
    """The (x, y, hue) of every plot to draw, and notes on the ones left out."""
    for name, role in ((x, "--x column"), (y, "--y column"), (hue, "--hue column")):
        if name is not None:
            check_column(rows, name, role)
    swept = swept_keys(rows)
    notes = []
    xs = [x] if x else swept
    if not xs:
        notes.append("no override takes more than one value over the jobs: no default plots")
    if y:
        if not _has_number(rows, y):
            raise UserInputError(
                f"--y column {y!r} has no numeric value in any job; choose a numeric metric "
                f"(e.g. {', '.join(DEFAULT_METRICS)})."
            )
        ys = [y]
    else:
        ys = [m for m in DEFAULT_METRICS if _has_number(rows, m)]
        for m in DEFAULT_METRICS:
            if m not in ys:
                notes.append(f"{m}: no job has a value, not plotted")
    plots = []
    for xk in xs:
        h = hue
        if h is None:
            others = [k for k in swept if k != xk]
            h = others[0] if len(others) == 1 else None
        plots += [(xk, yk, h) for yk in ys]
    return plots, notes


def _fmt(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table(rows, keys: list[str]) -> str:
    """A fixed-width text table of `keys` (the job column shortened to its number)."""
    head = ["job", *keys]
    body = []
    for r in rows:
        job = r["job"]
        num = job.split("_", 1)[0]
        body.append([num if num.isdigit() else job, *(_fmt(r.get(k)) for k in keys)])
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(b, widths, strict=True)) for b in body]
    return "\n".join(lines)


def summarize(args: argparse.Namespace) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = collect_runs(args.sweep_dir)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    plots, notes = plan_plots(rows, args.x, args.y, args.hue)  # checks the columns first

    out = Path(args.out) if args.out else Path(args.sweep_dir)
    written = [write_csv(rows, out / "summary.csv")]
    for x, y, hue in plots:
        written.append(plot_sweep(rows, x, y, hue, path=out / _file_name(x, y, hue)))

    keys = list(dict.fromkeys([*swept_keys(rows), *([args.x] if args.x else [])]))
    metrics = [m for m in (*TABLE_METRICS, "status") if any(m in r for r in rows)]
    if args.y and args.y not in metrics:
        metrics.append(args.y)
    print(table(rows, [*keys, *(m for m in metrics if m not in keys)]))
    for n in notes:
        print(f"note: {n}")
    for p in written:
        print(f"wrote {p}")


def _debug() -> bool:
    return os.environ.get("TORCH_DEMOOPT_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        summarize(args)
    except USER_ERRORS as e:
        if _debug():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        print(f"error: {msg}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
