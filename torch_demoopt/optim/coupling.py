"""Coupling the windows: one weighting and one way around per obstacle encounter.

Holes of the seed this fills (docs/design-notes.md, facts 1-2 and 7):

* **Windows disagree.** Windows that each weight the samples by their *own* reward (the
  sum over their own steps) fit their own means at the steps they share with their
  neighbours, and the neighbours' fits differ; every merge then stitches incompatible
  pieces and loses the obstacle, even when all windows see the same samples.
* **Straddling.** When an obstacle sits in the middle of the demonstrations, the
  reward-weighted samples split into one group per side. The weighted ML fit of
  eqs. 3.21-3.22 is mass-covering: it puts the mean between the groups, inside the
  obstacle.

In coupled mode all windows weight the same global sample trajectories, which allows one
decision per *obstacle encounter* instead of per window:

1. The active time steps (where some sample is penalised) form contiguous segments;
   segments closer than a window length are one encounter (some window sees both).
2. Per encounter, the normalised weights of all windows overlapping it are pooled by
   averaging. Each window's weights satisfy the KL bound and KL is convex in its first
   argument, so the pooled weights satisfy it too. Every overlapping window then fits its
   active block from the same pooled weights: the fits are marginals of one weighted
   sample set, hence consistent.
3. If the pooled weighted mean of the encounter is itself penalised by the reward, the fit
   would straddle the obstacle: the samples are split by the sign of their projection on
   the first principal axis of the pooled weighted samples (the axis separating the two
   groups) and only the side with more weight is kept.

Step 3 does nothing once the policy passes on one side; neither step does anything
without obstacles.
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
    return list(zip(starts, ends, strict=True))


def encounters(active_t: Tensor, window_size: int) -> list[tuple[int, int]]:
    """Active segments merged when some window of `window_size` steps sees two of them."""
    merged: list[tuple[int, int]] = []
    for t0, t1 in active_segments(active_t):
        if merged and t0 - merged[-1][1] < window_size - 1:
            merged[-1] = (merged[-1][0], t1)
        else:
            merged.append((t0, t1))
    return merged


def shared_weights(
    x: Tensor,
    active_t: Tensor,
    windows: Windows,
    base_mean: Tensor,
    reward_fn: Callable[[Tensor], Tensor],
) -> Callable[[Tensor], Tensor]:
    """Build the `couple` hook of `reps_step` for one iteration.

    Args:
        x: (N, T, D) the iteration's global samples.
        active_t: (T,) bool active steps.
        windows: the window layout.
        base_mean: (T, D) current policy mean (fills the steps outside an encounter when
            testing whether the pooled mean is penalised).
        reward_fn: per-step reward (N, T, D) -> (N, T).
    Returns:
        hook mapping normalised window weights (W, N) to coupled weights (W, N).
    """
    groups = encounters(active_t, windows.size)
    steps = windows.steps().to(x.device)  # (W, S)

    def couple(w: Tensor) -> Tensor:
        out = w.clone()
        if not groups:
            return out
        overlaps, pooled, segs, means = [], [], [], []
        probes = base_mean.expand(len(groups), *base_mean.shape).clone()  # (G, T, D)
        for g, (t0, t1) in enumerate(groups):
            overlap = ((steps >= t0) & (steps < t1)).any(-1)  # (W,)
            pool = w[overlap].mean(0)  # (N,)
            seg = x[:, t0:t1].reshape(x.shape[0], -1)  # (N, L*D)
            mean = pool @ seg
            probes[g, t0:t1] = mean.reshape(t1 - t0, -1)
            overlaps.append(overlap)
            pooled.append(pool)
            segs.append(seg)
            means.append(mean)
        # one reward call for every encounter's pooled mean (a call per encounter cost
        # more than the rollouts' own call for the 7-DoF arm's forward kinematics)
        with torch.inference_mode(False):  # the reward may use autograd (optimize's note)
            probe_reward = reward_fn(probes.clone())  # (G, T)
        for g, (t0, t1) in enumerate(groups):
            pool = pooled[g]
            if bool((probe_reward[g, t0:t1] < 0).any()):
                diff = segs[g] - means[g]
                cov = (diff * pool[:, None]).T @ diff
                axis = torch.linalg.eigh(cov)[1][:, -1]
                side = diff @ axis > 0
                if bool(pool[side].sum() < pool[~side].sum()):
                    side = ~side
                pool = pool * side
                pool = pool / pool.sum()
            out[overlaps[g]] = pool
        return out

    return couple
