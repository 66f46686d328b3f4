"""Saving and loading optimisation results (``result.pt``), and atomic file writes.

A result file is a `torch.save` of plain containers (dict, list, str, int, float, bool,
None) and CPU tensors only, so it loads with ``torch.load(path, weights_only=True)`` and
without this package installed::

    {"format": "torch_demoopt.result", "version": 1,
     "final":   {"mean": (T, D), "covariance": (T*D, T*D)},   # time-major flattening
     "demos":   {...}, "initial": {...},                       # same layout
     "windows": {"mean": (W, S, D), "covariance": (W, S*D, S*D)},
     "window_starts": (W,) int64,
     "history": {tag: (iterations,) float64},                  # TensorBoard tags
     "status": "converged" | "max_iterations" | "infeasible" | "time_budget" | "unchanged",
     "iterations": int, "seconds": float,
     "merge": {"kind": str, "repaired": bool, "kept_fraction": float},
     "eta": (W,) or None,
     "config": {...},  "metrics": {...},  "extra": {...}}

Every file is written atomically: to a temporary file in the target directory, flushed
to disk, then renamed over the target (`os.replace`), so a crash never leaves a
half-written file under the final name.
"""

from __future__ import annotations

import contextlib
import json
import os
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError

__all__ = [
    "FORMAT",
    "VERSION",
    "LoadedResult",
    "atomic_path",
    "load_result",
    "save_result",
    "write_json",
]

FORMAT = "torch_demoopt.result"
VERSION = 1


# --------------------------------------------------------------------------- atomic writes
@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; on success it replaces `path` atomically.

    On an exception the temporary file is removed and `path` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # not mkstemp: its 0600 mode would stick to the final file; a random name is as safe here
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: str | os.PathLike, data) -> None:
    """Write `data` as JSON atomically; NaN/inf are refused (they are not JSON)."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text)


# ------------------------------------------------------------------------------ plain data
def to_plain(value, where: str = "value"):
    """Recursively convert to what ``torch.load(weights_only=True)`` accepts.

    Mappings -> dict with str keys, sequences -> list, tensors -> detached CPU tensors,
    OmegaConf containers -> plain containers, numpy scalars/arrays -> Python / tensors.
    Raises TypeError naming the offending entry for anything else.
    """
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, Tensor):
        return value.detach().cpu()
    if isinstance(value, Mapping):
        return {str(k): to_plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if type(value).__module__ == "numpy":
        import numpy as np

        if isinstance(value, np.ndarray):
            return torch.from_numpy(value.copy())
        return value.item()
    if hasattr(value, "__dataclass_fields__"):
        import dataclasses

        return to_plain(dataclasses.asdict(value), where)
    raise TypeError(f"{where}: cannot store a {type(value).__name__} in a result file")


def _gaussian(g: TrajectoryGaussian) -> dict[str, Tensor]:
    return {"mean": g.mean.detach().cpu(), "covariance": g.covariance.detach().cpu()}


def save_result(
    path: str | os.PathLike,
    result,
    config=None,
    metrics: Mapping | None = None,
    extra: Mapping | None = None,
) -> Path:
    """Write an `OptimizationResult` to `path` atomically (format: module docstring).

    Args:
        path: target file, conventionally ``<run dir>/result.pt``.
        result: `torch_demoopt.OptimizationResult`.
        config: the run's config (dict, DictConfig or dataclass); stored as a plain dict.
        metrics: `compute_metrics` output.
        extra: more plain data (e.g. the demonstrations) stored under "extra".
    Returns:
        the path written.
    """
    merge = result.merge
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "final": _gaussian(result.final),
        "demos": _gaussian(result.demos),
        "initial": _gaussian(result.initial),
        "windows": _gaussian(result.windows),
        "window_starts": result.window_starts.detach().cpu(),
        "history": {str(k): v.detach().cpu() for k, v in result.history.items()},
        "status": str(result.status),
        "iterations": int(result.iterations),
        "seconds": float(result.seconds),
        "merge": {
            "kind": str(merge.kind),
            "repaired": bool(merge.repaired),
            "kept_fraction": float(merge.kept_fraction),
        },
        "eta": None if result.eta is None else result.eta.detach().cpu(),
        "config": to_plain(config or {}, "config"),
        "metrics": to_plain(metrics or {}, "metrics"),
        "extra": to_plain(extra or {}, "extra"),
    }
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


# ---------------------------------------------------------------------------------- loading
@dataclass
class LoadedResult:
    """A result file read back by `load_result`.

    final, demos, initial: TrajectoryGaussian, mean (T, D), covariance (T*D, T*D),
        time-major; ``.sample(n, generator)`` -> (n, T, D).
    windows: TrajectoryGaussian with batch (W,): mean (W, S, D).
    history: per-iteration tensors (iterations,) keyed by TensorBoard tag.
    """

    final: TrajectoryGaussian
    demos: TrajectoryGaussian
    initial: TrajectoryGaussian
    windows: TrajectoryGaussian
    window_starts: Tensor
    history: dict[str, Tensor]
    status: str
    iterations: int
    seconds: float
    merge: dict
    eta: Tensor | None
    config: dict
    metrics: dict
    extra: dict = field(default_factory=dict)
    version: int = VERSION

    @property
    def converged(self) -> bool:
        return self.status == "converged"


def load_result(path: str | os.PathLike, map_location="cpu") -> LoadedResult:
    """Read a ``result.pt`` written by `save_result` (safely: ``weights_only=True``).

    Args:
        path: the file.
        map_location: passed to `torch.load` (default: CPU).
    Raises:
        UserInputError: missing file, not a torch_demoopt result, or a format version this
            version of the package does not read.
    """
    path = Path(path)
    if path.is_dir() and (path / "result.pt").is_file():
        raise UserInputError(f"{path} is a run folder; give its result file, {path / 'result.pt'}")
    if not path.is_file():
        raise UserInputError(f"{path}: no such result file; give the result.pt of a run.")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not our file"
        why = " ".join(str(e).split())
        why = why if len(why) <= 160 else why[:157] + "..."  # torch's text can run to pages
        raise UserInputError(
            f"{path}: cannot be read as a torch_demoopt result ({type(e).__name__}: {why}); "
            "give the result.pt of a run."
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        hint = ""
        if isinstance(found, str) and "stomp" in found.lower():
            hint = " It is a method=stomp result: read it with tasks.stomp_run.load_stomp_result."
        raise UserInputError(
            f"{path}: not a torch_demoopt result file (format {found!r}, expected "
            f"{FORMAT!r}).{hint}"
        )
    if data.get("version") != VERSION:
        raise UserInputError(
            f"{path}: result format version {data.get('version')!r} is not supported by this "
            f"torch_demoopt (reads version {VERSION}); load it with the version that wrote it."
        )
    try:
        return LoadedResult(
            final=TrajectoryGaussian.from_state_dict(data["final"]),
            demos=TrajectoryGaussian.from_state_dict(data["demos"]),
            initial=TrajectoryGaussian.from_state_dict(data["initial"]),
            windows=TrajectoryGaussian.from_state_dict(data["windows"]),
            window_starts=data["window_starts"],
            history=dict(data["history"]),
            status=data["status"],
            iterations=data["iterations"],
            seconds=data["seconds"],
            merge=dict(data["merge"]),
            eta=data.get("eta"),
            config=data.get("config", {}),
            metrics=data.get("metrics", {}),
            extra=data.get("extra", {}),
            version=data["version"],
        )
    except (KeyError, TypeError, ValueError) as e:
        raise UserInputError(f"{path}: result file is incomplete or corrupt ({e!r}).") from None
