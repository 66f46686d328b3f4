"""What the Hydra entry points (experiments/*.py) share: threads and error reporting.

Errors a user can fix (bad value, missing file, impossible setting) print one line
``error: ...`` on stderr and exit with code 2, without a traceback; numerical breakdowns
(a covariance that stopped being positive definite, NaN statistics) one line with what to
try and code 3; Ctrl-C code 130 with what was written. ``TORCH_DEMOOPT_DEBUG=1`` (or
``hydra.verbose=true``) re-raises with the traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf.errors import OmegaConfBaseException

from torch_demoopt.errors import UserInputError

__all__ = ["NUMERICAL_ERRORS", "USER_ERRORS", "debug_enabled", "run_guarded", "threads"]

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


def run_guarded(job: Callable[[], dict], run_dir: Path, complete: tuple[str, ...]) -> dict:
    """Run `job`; turn user and numerical errors and Ctrl-C into one line and an exit code.

    Args:
        job: the run, returning its metrics.
        run_dir: the run directory (named in the Ctrl-C message).
        complete: files whose presence makes a run complete (reported after Ctrl-C).
    """
    try:
        return job()
    except KeyboardInterrupt:
        if debug_enabled():
            raise
        done = [n for n in complete if (run_dir / n).is_file()]
        what = f"{' and '.join(done)} complete" if done else f"no {' or '.join(complete)} written"
        print(f"error: interrupted (Ctrl-C); {what} in {run_dir}", file=sys.stderr, flush=True)
        sys.exit(130)
    except USER_ERRORS as e:
        if debug_enabled():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        print(f"error: {msg}", file=sys.stderr, flush=True)
        sys.exit(2)
    except NUMERICAL_ERRORS as e:
        if debug_enabled():
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        print(
            f"error: numerical failure ({type(e).__name__}): {msg}. Nothing was written as a "
            "result. Try dtype=float64, a larger task.regularization.strength or a smaller "
            "optimizer.epsilon; TORCH_DEMOOPT_DEBUG=1 shows the traceback.",
            file=sys.stderr,
            flush=True,
        )
        sys.exit(3)
