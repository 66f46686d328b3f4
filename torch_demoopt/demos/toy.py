"""The thesis' toy demonstrations (seed section 3.2, Figs. 3.7-3.12) as planar curves.

The toy sets of `torch_demoopt.demos.synthetic` are 1-D: one value y over the phase s in
[0, 1]. Their obstacles live in the (s, y) plane of the thesis' figures (a disc traversed by
part of the demonstrations), but scenes and grid distance fields are 2-D or 3-D only
(`torch_demoopt.scene.Scene`). This module therefore lifts a 1-D set to 2-D curves

    x_k(t) = (s_t, y_k(t)),   s_t = t / (T - 1),

so that the letter task (torch_demoopt/tasks/letter.py), its scenes, rewards, metrics and
figures work on them unchanged. The phase coordinate is the same in every demonstration: it
has no demonstrated variance, so the demonstration distribution gives it only the small
fallback variance of `distributions.fit.dof_scale` (std 1 % of the phase range before the
shrinkage): the optimiser effectively cannot move it, and the trajectory distribution is
the 1-D one of the thesis plus an (almost) frozen time axis. Metrics averaged over DoFs
(``variance_ratio_far``, ``jerk_ratio``) average over both coordinates; read the y
coordinate alone from ``result.pt`` when that matters.

Sources are named like demonstration files, ``synthetic:<name>`` or ``synthetic:<name>:<K>``
(K demonstrations, default `DEFAULT_K`), with <name> one of `TOY_SOURCES`.
"""

from __future__ import annotations

import torch

from torch_demoopt.demos.demonstrations import Demonstrations
from torch_demoopt.demos.synthetic import half_smooth_half_rough, smooth_1d
from torch_demoopt.errors import UserInputError

__all__ = ["DEFAULT_K", "PREFIX", "TOY_SOURCES", "is_toy_source", "load_toy", "phase_lift"]

PREFIX = "synthetic:"
DEFAULT_K = 10
TOY_SOURCES = {"smooth_1d": smooth_1d, "half_smooth_half_rough": half_smooth_half_rough}


def is_toy_source(spec) -> bool:
    """Whether a ``task.demos`` value names a toy set (``synthetic:...``)."""
    return isinstance(spec, str) and spec.startswith(PREFIX)


def phase_lift(demos: Demonstrations) -> Demonstrations:
    """1-D demonstrations (K, T, 1) -> planar curves (K, T, 2) of (phase, value).

    Args:
        demos: positions (K, T, 1) [units].
    Returns:
        `Demonstrations` with positions (K, T, 2): [..., 0] the phase t / (T - 1) in [0, 1]
        (the same for every demo), [..., 1] the value [units]; dof_names ("phase", "y").
    """
    x = demos.positions
    if x.dim() != 3 or x.shape[-1] != 1:
        raise UserInputError(
            f"{demos.source}: phase_lift needs 1-D demonstrations (K, T, 1), got shape "
            f"{tuple(x.shape)}."
        )
    K, T, _ = x.shape  # noqa: N806
    s = torch.linspace(0.0, 1.0, T, dtype=x.dtype, device=x.device)
    lifted = torch.cat([s[None, :, None].expand(K, T, 1), x], dim=-1)  # (K, T, 2)
    return Demonstrations(
        positions=lifted,
        names=list(demos.names),
        dof_names=["phase", "y"],
        units=demos.units,
        source=demos.source,
    )


def load_toy(
    spec: str, points: int, seed: int = 0, dtype: torch.dtype = torch.float64
) -> Demonstrations:
    """A toy set named by `spec`, lifted to (phase, value) curves.

    Args:
        spec: ``"synthetic:<name>"`` or ``"synthetic:<name>:<K>"``, <name> in `TOY_SOURCES`.
        points: T, time steps.
        seed: seeds the generator the set is drawn with (``task.demo_seed``).
        dtype: of the positions.
    Returns:
        `Demonstrations`, positions (K, T, 2) [a.u.]: phase and value.
    Raises:
        UserInputError: unknown name, bad K, or the generator's own checks (T, K).
    """
    if not is_toy_source(spec):
        raise UserInputError(f"task.demos={spec!r} is not a toy source ('{PREFIX}<name>[:K]').")
    name, _, k_text = spec[len(PREFIX) :].partition(":")
    if name not in TOY_SOURCES:
        raise UserInputError(
            f"task.demos={spec!r}: unknown toy set {name!r}; choose one of "
            f"{[PREFIX + n for n in TOY_SOURCES]} (optionally followed by ':<K>')."
        )
    K = DEFAULT_K  # noqa: N806
    if k_text:
        try:
            K = int(k_text)  # noqa: N806
        except ValueError:
            K = -1  # noqa: N806
        if K < 2:
            raise UserInputError(
                f"task.demos={spec!r}: the number of demonstrations after ':' must be an "
                f"integer >= 2, got {k_text!r}."
            )
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise UserInputError(f"task.demo_seed={seed!r} must be an integer.")
    g = torch.Generator().manual_seed(seed)
    demos = TOY_SOURCES[name](K, points, g, dtype=dtype)
    return phase_lift(demos)
