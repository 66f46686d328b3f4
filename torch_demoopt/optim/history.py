"""Per-iteration bookkeeping shared by the optimisation loops (optim/optimize.py,
optim/deformation.py): the history's tags, the reward's contract, the convergence test."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError

__all__ = ["HISTORY_TAGS", "check_reward", "converged", "record_iteration"]

# the per-iteration statistics of `OptimizationResult.history` (TensorBoard tags)
HISTORY_TAGS = (
    "reward/mean",
    "kl/demos",
    "reps/eta",
    "reps/ess",
    "reps/kl_step",
    "reps/step_fraction",
    "reward/free_fraction",
)


def record_iteration(hist, stats: dict, it: int, x: Tensor, callback, bar) -> None:
    """Append one iteration's statistics to `hist` (refusing NaN/inf), then report them to
    the callback and the progress bar (None: no bar)."""
    for k, v in stats.items():
        hist[k].append(v)
    if not all(math.isfinite(v) for v in stats.values()):
        raise FloatingPointError(f"non-finite optimisation statistics at iteration {it}: {stats}")
    if callback is not None:
        callback(it, stats, x)
    if bar is not None:
        bar.set_postfix(reward=f"{stats['reward/mean']:.3g}", kl=f"{stats['kl/demos']:.3g}")


def check_reward(r: Tensor, shape: tuple[int, int]) -> None:
    if not isinstance(r, Tensor):
        raise UserInputError(
            f"reward_fn must return a torch.Tensor of per-step rewards {shape}, got "
            f"{type(r).__name__}"
        )
    if tuple(r.shape) != shape:
        raise ValueError(
            f"reward_fn must return per-step rewards of shape {shape}, got {tuple(r.shape)}"
        )
    if not bool(torch.isfinite(r).all()):
        raise FloatingPointError("reward_fn returned NaN or inf")


def converged(hist: dict[str, list[float]], patience: int, tol: float) -> bool:
    """Expected reward and KL to the demos both settled: their means over the last two
    blocks of `patience` iterations differ by at most `tol` relative (floor 1)."""
    for key in ("reward/mean", "kl/demos"):
        values = hist[key]
        if len(values) < 2 * patience:
            return False
        recent = sum(values[-patience:]) / patience
        before = sum(values[-2 * patience : -patience]) / patience
        if abs(recent - before) > tol * max(abs(recent), abs(before), 1.0):
            return False
    return True
