"""Merging window distributions into one trajectory distribution (seed section 3.1.2).

Input everywhere: window means (W, S*D) and covariances (W, S*D, S*D) laid out by a
`Windows` object; output: a global `TrajectoryGaussian` and a `MergeInfo`.

* ``average`` -- seed eq. 3.25: every mean entry and every covariance entry is the average
  over the windows that contain it; entries no window contains are zero. The result need
  not be positive definite (neighbouring windows that disagree, or simply the zero band
  edge); it is then repaired to the nearest positive definite matrix (eigenvalue clipping)
  and ``MergeInfo.repaired`` says so.
* ``blend`` -- the seed's pseudo code: sample every window, match each merged trajectory to
  a sample of the next window by the L1 distance of their overlap, blend linearly over the
  overlap, and fit a Gaussian to the merged samples by ML. Two choices where the pseudo code
  is loose: matching is the optimal one-to-one assignment (scipy's Hungarian solver) of the
  same L1 cost instead of a greedy pass whose result depends on the order; and the line
  ``match(delta < mean(delta) * eps) = -1`` is read as dropping *bad* matches, those whose
  cost exceeds ``mismatch`` times the mean cost (the literal reading drops the best ones).
* ``chain`` -- ours: a Gauss-Markov chain. The first window's Gaussian times, for every
  further window, its conditional of the newly covered steps given the steps earlier windows
  already cover: p(x) = p_1(x_W1) prod_w p_w(x_new | x_seen). A product of proper conditionals
  is always a proper Gaussian (positive definite for any window inputs, consistent or not);
  it keeps each window's full correlation, and when the windows are consistent marginals of
  one Gaussian its window marginals are exactly theirs. In information form it is the
  junction-tree sum Lambda = sum_w pad(Sigma_w^-1) - pad(Sigma_w,seen^-1), one batched
  computation over all windows. It is the final merge by default. Inside the coupled loop
  the averaging merge is used instead (see `optim.optimize`): chaining windows that still
  disagree slightly amplifies the disagreement through the regressions, averaging damps it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.distributions.linalg import (
    cholesky,
    is_positive_definite,
    masked_inverse,
    nearest_positive_definite,
    symmetrize,
)
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.windows import Windows

MERGES = ("chain", "average", "blend")


@dataclass
class MergeInfo:
    kind: str
    repaired: bool = False  # covariance was not positive definite and was repaired
    kept_fraction: float = 1.0  # blend: fraction of sample chains that survived matching


def _flat_index(windows: Windows, D: int) -> Tensor:  # noqa: N803
    """(W, S*D) global flat index of every window coordinate."""
    steps = windows.steps()
    return (steps[..., None] * D + torch.arange(D)).reshape(windows.W, -1)


def _scatter_blocks(blocks: Tensor, idx: Tensor, M: int) -> Tensor:  # noqa: N803
    out = blocks.new_zeros(M, M)
    idx = idx.to(blocks.device)
    return out.index_put_((idx[:, :, None], idx[:, None, :]), blocks, accumulate=True)


def _scatter_vec(vecs: Tensor, idx: Tensor, M: int) -> Tensor:  # noqa: N803
    return vecs.new_zeros(M).index_put_((idx.to(vecs.device),), vecs, accumulate=True)


def chain_merge(
    mean: Tensor, cov: Tensor, windows: Windows, D: int
) -> tuple[TrajectoryGaussian, MergeInfo]:  # noqa: N803
    """Gauss-Markov chain of the windows (see module docstring).

    Args:
        mean: (W, S*D) window means, cov: (W, S*D, S*D) window covariances (time-major);
        windows: their layout; D: degrees of freedom.
    Returns:
        the merged Gaussian, mean (T, D), covariance (T*D, T*D), and a `MergeInfo`.
    """
    M = windows.T * D  # noqa: N806
    idx = _flat_index(windows, D)
    seen = windows.seen_before().to(mean.device).repeat_interleave(D, dim=-1)  # (W, S*D)
    prec_w = torch.cholesky_inverse(cholesky(cov, "window covariance"))
    prec_seen = masked_inverse(cov, seen)
    lam_blocks = prec_w - prec_seen
    h_blocks = (lam_blocks @ mean[..., None])[..., 0]
    lam = symmetrize(_scatter_blocks(lam_blocks, idx, M))
    h = _scatter_vec(h_blocks, idx, M)
    chol_lam = cholesky(lam, "chain-merged precision")
    cov_g = symmetrize(torch.cholesky_inverse(chol_lam))
    mean_g = torch.cholesky_solve(h[:, None], chol_lam)[:, 0]
    return TrajectoryGaussian.from_flat(mean_g, cov_g, D), MergeInfo("chain")


def average_merge(
    mean: Tensor, cov: Tensor, windows: Windows, D: int
) -> tuple[TrajectoryGaussian, MergeInfo]:  # noqa: N803
    """Seed eq. 3.25, repaired to the nearest positive definite matrix where needed.

    Args:
        mean: (W, S*D) window means, cov: (W, S*D, S*D) window covariances (time-major);
        windows: their layout; D: degrees of freedom.
    Returns:
        the merged Gaussian, mean (T, D), covariance (T*D, T*D), and a `MergeInfo`.
    """
    M = windows.T * D  # noqa: N806
    idx = _flat_index(windows, D)
    ones_v = torch.ones_like(mean)
    count_v = _scatter_vec(ones_v, idx, M)
    count_m = _scatter_blocks(torch.ones_like(cov), idx, M)
    mean_g = _scatter_vec(mean, idx, M) / count_v
    cov_g = _scatter_blocks(cov, idx, M) / count_m.clamp_min(1.0)
    cov_g = symmetrize(cov_g)
    repaired = False
    if not bool(is_positive_definite(cov_g)):
        cov_g, _ = nearest_positive_definite(cov_g)
        repaired = True
    return TrajectoryGaussian.from_flat(mean_g, cov_g, D), MergeInfo("average", repaired=repaired)


def blend_merge(
    mean: Tensor,
    cov: Tensor,
    windows: Windows,
    D: int,  # noqa: N803
    samples: int = 1000,
    generator: torch.Generator | None = None,
    mismatch: float = 3.0,
) -> tuple[TrajectoryGaussian, MergeInfo]:
    """Sample, match and blend (seed pseudo code of section 3.1.2), then ML fit.

    Args:
        mean: (W, S*D), cov: (W, S*D, S*D) the windows (time-major); windows, D: as above;
        samples: per window; generator: their randomness; mismatch: a matched pair of
            overlapping pieces blends while its L1 mismatch is at most this many times the
            mean mismatch of the overlap (the others are dropped).
    Returns:
        the merged Gaussian, mean (T, D), covariance (T*D, T*D), and a `MergeInfo`.
    """
    from scipy.optimize import linear_sum_assignment  # here: scipy.optimize takes 0.3 s to import

    S = windows.size  # noqa: N806
    local = TrajectoryGaussian.from_flat(mean, cov, D)
    tau = local.sample(samples, generator)  # (W, n, S, D)
    merged = tau[0]  # (n, S, D), covers steps [0, S)
    end = S
    for w in range(1, windows.W):
        start = int(windows.starts[w])
        overlap = end - start
        nxt = tau[w]
        if overlap <= 0:
            merged = torch.cat([merged, nxt], 1)
            end = start + S
            continue
        a, b = merged[:, -overlap:], nxt[:, :overlap]
        cost = (a[:, None] - b[None]).abs().sum((-2, -1))  # (k, l) L1 mismatch of overlaps
        rows, cols = linear_sum_assignment(cost.detach().cpu().numpy())
        rows_t, cols_t = torch.as_tensor(rows), torch.as_tensor(cols)
        delta = cost[rows_t, cols_t]
        keep = delta <= mismatch * delta.mean()
        rows_t, cols_t = rows_t[keep.cpu()], cols_t[keep.cpu()]
        alpha = 1.0 / (overlap + 1)
        ramp = alpha * torch.arange(1, overlap + 1, dtype=mean.dtype, device=mean.device)
        x1, x2 = merged[rows_t], nxt[cols_t]
        blended = (1 - ramp)[None, :, None] * x1[:, -overlap:] + ramp[None, :, None] * x2[
            :, :overlap
        ]
        merged = torch.cat([x1[:, :-overlap], blended, x2[:, overlap:]], 1)
        end = start + S
    n_kept = merged.shape[0]
    M = windows.T * D  # noqa: N806
    if n_kept < 2:
        raise RuntimeError("blend merge: fewer than two sample chains survived matching")
    flat = merged.reshape(n_kept, M)
    mean_g = flat.mean(0)
    diff = flat - mean_g
    cov_g = symmetrize(diff.T @ diff / (n_kept - 1))
    # with fewer chains than dimensions the ML covariance is singular: tiny ridge
    ridge = 1e-6 * cov_g.diagonal().mean().clamp_min(1e-300)
    cov_g = cov_g + ridge * torch.eye(M, dtype=cov_g.dtype, device=cov_g.device)
    repaired = False
    if not bool(is_positive_definite(cov_g)):
        cov_g, _ = nearest_positive_definite(cov_g)
        repaired = True
    return TrajectoryGaussian.from_flat(mean_g, cov_g, D), MergeInfo(
        "blend", repaired=repaired, kept_fraction=n_kept / samples
    )


def merge_windows(
    kind: str,
    mean: Tensor,
    cov: Tensor,
    windows: Windows,
    D: int,  # noqa: N803
    generator: torch.Generator | None = None,
    samples: int = 1000,
    mismatch: float = 3.0,
) -> tuple[TrajectoryGaussian, MergeInfo]:
    """Dispatch on `kind` in {"chain", "average", "blend"}."""
    if kind == "chain":
        return chain_merge(mean, cov, windows, D)
    if kind == "average":
        return average_merge(mean, cov, windows, D)
    if kind == "blend":
        return blend_merge(mean, cov, windows, D, samples, generator, mismatch)
    raise UserInputError(f"merge.kind={kind!r} is unknown; choose one of {list(MERGES)}")
