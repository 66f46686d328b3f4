"""Sliding windows over the time axis (seed section 3.1.2).

A window covers S consecutive time steps; windows start every `stride` steps (stride 1 is
the seed's eq. 3.25 layout) and the last one is shifted to end exactly at T, so every
step is covered. Size S = T means a single window over the whole movement.

Window sizes are given in points (``11``) or as a fraction of T (``"3/15"`` or ``0.2``),
as the seed writes them ("a 3/15 window").
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError


def parse_window_size(size: int | float | str, T: int) -> int:  # noqa: N803
    """Window size in time steps from `11`, `"11"`, `"3/15"` or `0.2` (fraction of T)."""
    try:
        if isinstance(size, bool):
            raise TypeError
        if isinstance(size, str) and "/" in size:
            frac = Fraction(size.strip())
            points = round(float(frac) * T)
        elif isinstance(size, float) or (isinstance(size, str) and "." in size):
            value = float(size)
            if value > 1.0 and not value.is_integer():
                raise TypeError  # 3.5 points: neither a point count nor a fraction
            points = round(value * T) if value <= 1.0 else int(value)
        else:
            points = int(size)
    except (TypeError, ValueError, ZeroDivisionError):
        raise UserInputError(
            f"window.size={size!r} is not a window size; give points (11) or a fraction "
            f"of T ('3/15' or 0.2)"
        ) from None
    if not 2 <= points <= T:
        raise UserInputError(
            f"window.size={size!r} gives {points} points, but it must be between 2 and "
            f"task.points={T}; use window.size={T} for a single window"
        )
    return points


@dataclass(frozen=True)
class Windows:
    """Resolved layout: `starts` (W,) first step of each window, `size` S, horizon T."""

    starts: Tensor
    size: int
    T: int

    @classmethod
    def build(cls, T: int, size: int | float | str, stride: int = 1) -> Windows:  # noqa: N803
        S = parse_window_size(size, T)  # noqa: N806
        if not isinstance(stride, int) or not 1 <= stride <= S:
            raise UserInputError(
                f"window.stride={stride!r} must be an integer between 1 and the window size {S}"
            )
        starts = list(range(0, T - S + 1, stride))
        if starts[-1] != T - S:
            starts.append(T - S)
        return cls(torch.tensor(starts, dtype=torch.long), S, T)

    @property
    def W(self) -> int:  # noqa: N802
        return len(self.starts)

    def steps(self) -> Tensor:
        """(W, S) time steps of each window."""
        return self.starts[:, None] + torch.arange(self.size)

    def seen_before(self) -> Tensor:
        """(W, S) bool: the step is covered by an earlier window (the chain's overlap)."""
        ends = self.starts + self.size  # exclusive end of each window
        prev_end = torch.cat([ends.new_zeros(1), torch.cummax(ends, 0).values[:-1]])
        return self.steps() < prev_end[:, None]

    def _regular(self) -> int | None:
        """The stride when the starts are 0, s, 2s, ... (a strided view can slice them)."""
        starts = self.starts.tolist()
        step = starts[1] - starts[0] if len(starts) > 1 else 1
        if starts == list(range(0, step * len(starts), step)):
            return step
        return None

    def gather(self, x: Tensor) -> Tensor:
        """Samples (N, T, D) -> per-window (W, N, S, D).

        A strided view of `x` where the starts allow it (stride 1 always does): indexing
        copies every sample W times, which cost more than the REPS step's products on the
        letter benchmark (0.5 ms of a 12 ms iteration). Callers that need a contiguous
        tensor get one from their first arithmetic on it."""
        step = self._regular()
        if step is None:
            return x[:, self.steps().to(x.device)].transpose(0, 1)
        # unfold: (N, W, D, S) windows of `size` steps every `step` steps
        return x.unfold(1, self.size, step)[:, : self.W].permute(1, 0, 3, 2)

    def sum_over_windows(self, per_step: Tensor) -> Tensor:
        """(N, T) per-step values -> (W, N) sums over each window's steps."""
        step = self._regular()
        if step is None:
            steps = self.steps().to(per_step.device)  # (W, S)
            return per_step[:, steps].sum(-1).T
        return per_step.unfold(1, self.size, step)[:, : self.W].sum(-1).T

    def coverage(self) -> Tensor:
        """(T,) number of windows containing each step."""
        return torch.bincount(self.steps().reshape(-1), minlength=self.T)
