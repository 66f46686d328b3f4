"""Choosing one way around each obstacle (a hole the seed leaves open).

When an obstacle sits in the middle of the demonstrations, the reward-weighted samples of
a window split into two groups, one passing on each side. The weighted ML fit of
eqs. 3.21-3.22 is mass-covering: it puts the new mean *between* the groups, inside the
obstacle, and the Gaussian straddles it. With a single window the symmetry eventually
breaks by chance; with sliding windows each window breaks it on its own, neighbours choose
different sides, and every merge loses the obstacle (NOTES-method.md, facts 1-2).

The fix is one decision per obstacle encounter, shared by all windows. In coupled mode all
windows weight the same global sample trajectories, so a side can be chosen per *sample*:

1. the active time steps (where some sample is penalised) form contiguous segments, one
   per obstacle encounter;
2. per segment, pool the weights of the windows overlapping it and form the weighted mean
   of the segment; if that mean is itself penalised by the reward, the fit would straddle;
3. then split the samples by the sign of their projection on the first principal axis of
   the pooled weighted samples (the axis that separates the two groups) and keep only the
   side with more weight, in every window overlapping the segment.

A segment whose weighted mean is collision-free is left alone, so the rule does nothing
once the policy has settled on one side, and nothing at all without obstacles.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from torch_demoopt.optim.windows import Windows


def active_segments(active_t: Tensor) -> list[tuple[int, int]]:
    """(T,) bool -> list of [start, end) runs of consecutive True steps."""
    a = active_t.to(torch.int8).cpu()
    edges = torch.diff(torch.cat([a.new_zeros(1), a, a.new_zeros(1)]))
    starts = torch.nonzero(edges == 1).reshape(-1).tolist()
    ends = torch.nonzero(edges == -1).reshape(-1).tolist()
    return list(zip(starts, ends))


def side_selector(
    x: Tensor,
    active_t: Tensor,
    windows: Windows,
    base_mean: Tensor,
    reward_fn: Callable[[Tensor], Tensor],
) -> Callable[[Tensor], Tensor]:
    """Build the `select` hook of `reps_step` for one iteration.

    Args:
        x: (N, T, D) the iteration's global samples.
        active_t: (T,) bool active steps.
        windows: the window layout.
        base_mean: (T, D) current policy mean (fills the steps outside a segment).
        reward_fn: per-step reward, used to test whether a segment's weighted mean collides.
    """
    segments = active_segments(active_t)
    steps = windows.steps().to(x.device)  # (W, S)

    def select(w: Tensor) -> Tensor:
        keep = torch.ones_like(w, dtype=torch.bool)  # (W, N)
        for t0, t1 in segments:
            overlap = ((steps >= t0) & (steps < t1)).any(-1)  # (W,)
            pooled = w[overlap].sum(0)
            pooled = pooled / pooled.sum()
            seg = x[:, t0:t1].reshape(x.shape[0], -1)  # (N, L*D)
            mean = pooled @ seg
            probe = base_mean.clone()
            probe[t0:t1] = mean.reshape(t1 - t0, -1)
            if not bool((reward_fn(probe[None])[0, t0:t1] < 0).any()):
                continue  # the weighted mean clears the obstacle: no straddling
            diff = seg - mean
            cov = (diff * pooled[:, None]).T @ diff
            axis = torch.linalg.eigh(cov)[1][:, -1]
            side = diff @ axis > 0
            heavier = pooled[side].sum() >= pooled[~side].sum()
            chosen = side if bool(heavier) else ~side
            keep[overlap] &= chosen[None, :]
        return keep

    return select
