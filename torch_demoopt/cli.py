"""What the Hydra entry points (experiments/*.py) share: threads and error reporting.

Errors a user can fix (bad value, missing file, impossible setting) print one line
``error: ...`` on stderr and exit with code 2, without a traceback; numerical breakdowns
(a covariance that stopped being positive definite, NaN statistics) one line with what to
try and code 3; Ctrl-C code 130 with what was written. ``TORCH_DEMOOPT_DEBUG=1`` (or
``hydra.verbose=true``) re-raises with the traceback.

In a sweep (``-m``) such an error ends only its job: the message goes to stderr and to
``error.txt`` in the job's folder (no result is written there), the other jobs run, and
`FailedJobsReport` (a Hydra callback, conf/config.yaml) lists the failed jobs at the end and
exits with the first failure's code. A sweep with one impossible combination of values then
still gives every other job's result.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

import torch
from hydra.experimental.callback import Callback
from omegaconf.errors import OmegaConfBaseException

from torch_demoopt.errors import UserInputError
from torch_demoopt.sweeps import ERROR_FILE  # a failed sweep job's "<exit code> <message>"

__all__ = [
    "ERROR_FILE",
    "NUMERICAL_ERRORS",
    "USER_ERRORS",
    "FailedJobsReport",
    "debug_enabled",
    "run_guarded",
    "threads",
]


NUMERICAL_ERRORS = (ArithmeticError, torch.linalg.LinAlgError)
USER_ERRORS = (UserInputError, OSError, OmegaConfBaseException)


def threads() -> int:
    """Torch threads of a run: ``TORCH_DEMOOPT_THREADS``, default 1 (on a small shared
    machine two threads are often much slower than one)."""
    raw = os.environ.get("TORCH_DEMOOPT_THREADS", "1")
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise UserInputError(f"TORCH_DEMOOPT_THREADS={raw!r} must be a positive integer.")
    return n


def debug_enabled() -> bool:
    if os.environ.get("TORCH_DEMOOPT_DEBUG", "") not in ("", "0"):
        return True
    try:
        from hydra.core.hydra_config import HydraConfig

        return bool(HydraConfig.get().verbose)
    except ValueError:  # HydraConfig not set (called outside @hydra.main)
        return False


def _in_sweep() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except (ValueError, ImportError):  # not inside @hydra.main
        return False


def _fail(code: int, message: str, run_dir: Path) -> None:
    """Report a job's error; exit, or in a sweep record it and let the sweep go on."""
    print(message, file=sys.stderr, flush=True)
    if not _in_sweep():
        sys.exit(code)
    from torch_demoopt.io import atomic_path

    with atomic_path(run_dir / ERROR_FILE) as tmp:
        tmp.write_text(f"{code} {message}\n")


def run_guarded(job: Callable[[], dict], run_dir: Path, complete: tuple[str, ...]) -> dict | None:
    """Run `job`; turn user and numerical errors and Ctrl-C into one line and an exit code.

    Args:
        job: the run, returning its metrics.
        run_dir: the run directory (named in the Ctrl-C message).
        complete: files whose presence makes a run complete (reported after Ctrl-C).
    Returns:
        the job's metrics; None when the job failed inside a sweep (module docstring).
    """
    try:
        return job()
    except KeyboardInterrupt:
        if debug_enabled():
            raise
        done = [n for n in complete if (run_dir / n).is_file()]
        what = f"{' and '.join(done)} complete" if done else f"no {' or '.join(complete)} written"
        print(f"error: interrupted (Ctrl-C); {what} in {run_dir}", file=sys.stderr, flush=True)
        sys.exit(130)  # also in a sweep: Ctrl-C stops all of it
    except USER_ERRORS as e:
        if debug_enabled():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        _fail(2, f"error: {msg}", run_dir)
    except NUMERICAL_ERRORS as e:
        if debug_enabled():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        _fail(
            3,
            f"error: numerical failure ({type(e).__name__}): {msg}. Nothing was written as a "
            "result. Try dtype=float64, a larger task.regularization.strength or a smaller "
            "optimizer.epsilon; TORCH_DEMOOPT_DEBUG=1 shows the traceback.",
            run_dir,
        )
    return None


class FailedJobsReport(Callback):
    """Hydra callback: after a sweep, name the jobs that failed and exit with an error code.

    Reads the ``error.txt`` files the failed jobs left (`run_guarded`), so it works with
    any launcher, including those that run the jobs in other processes.
    """

    def on_multirun_end(self, config, **kwargs) -> None:
        root = Path(str(config.hydra.sweep.dir))
        failed = sorted(root.glob(f"*/{ERROR_FILE}"))
        if not failed:
            return
        lines = [p.read_text().strip() for p in failed]
        names = ", ".join(p.parent.name.split("_", 1)[0] for p in failed)
        print(
            f"error: {len(failed)} sweep job(s) failed (job {names}; each folder's "
            f"{ERROR_FILE} says why); the other jobs' results are complete.",
            file=sys.stderr,
            flush=True,
        )
        sys.exit(int(lines[0].split(" ", 1)[0]))
