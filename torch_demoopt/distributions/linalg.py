"""Small batched linear-algebra helpers for Gaussians over trajectories.

Everything works on a leading batch of matrices `(..., M, M)`; the window axis of the
optimiser is such a batch axis.

Masked blocks: the optimiser needs marginals and conditionals on sets of coordinates
that differ per window (the time steps an obstacle touches). Instead of ragged slices we
keep full `(..., M, M)` matrices and a boolean mask `(..., M)`: the block `A` of a
covariance `S` is embedded as `S_AA (+) I` (identity on the unmasked coordinates), which
has the same Cholesky factor, inverse and determinant on `A` and is trivially positive
definite elsewhere. `masked_inverse` returns `S_AA^{-1}` padded with zeros.
"""

from __future__ import annotations

import torch
from torch import Tensor


def symmetrize(a: Tensor) -> Tensor:
    """(..., M, M) -> (A + A^T) / 2."""
    return 0.5 * (a + a.mT)


def cholesky(cov: Tensor, what: str = "covariance") -> Tensor:
    """Lower Cholesky factor of (..., M, M) matrices; a clear error when one is not PD."""
    chol, info = torch.linalg.cholesky_ex(cov)
    if bool((info > 0).any()):
        bad = torch.nonzero(info.reshape(-1) > 0).reshape(-1)[:5].tolist()
        raise torch.linalg.LinAlgError(
            f"{what} is not positive definite (batch entries {bad}); "
            "regularise it or repair it with nearest_positive_definite()"
        )
    return chol


def is_positive_definite(cov: Tensor) -> Tensor:
    """(..., M, M) -> (...) bool: the Cholesky factorisation succeeds."""
    return torch.linalg.cholesky_ex(cov)[1] == 0


def nearest_positive_definite(cov: Tensor, rel_floor: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Nearest (Frobenius) symmetric matrix with eigenvalues >= a floor.

    Args:
        cov: (..., M, M) symmetric (or nearly) matrices.
        rel_floor: eigenvalue floor relative to the mean diagonal entry; raised to what the
            dtype can factorise (about 10 M eps: float32 needs a much higher floor).

    Returns:
        repaired (..., M, M) and `changed` (...) bool, True where an eigenvalue was clipped.
    Clipping the spectrum of the symmetric part is the Frobenius-nearest PSD matrix
    (Higham 1988); the floor makes it strictly definite.
    """
    sym = symmetrize(cov)
    evals, evecs = torch.linalg.eigh(sym)
    m = cov.shape[-1]
    rel = max(rel_floor, 10.0 * m * torch.finfo(cov.dtype).eps)
    scale = sym.diagonal(dim1=-2, dim2=-1).mean(-1).abs().clamp_min(torch.finfo(cov.dtype).tiny)
    floor = (rel * scale)[..., None]
    changed = (evals < floor).any(-1)
    repaired = sym
    for _ in range(4):  # rounding can still leave it indefinite: raise the floor
        clipped = torch.maximum(evals, floor)
        repaired = symmetrize((evecs * clipped[..., None, :]) @ evecs.mT)
        repaired = torch.where(changed[..., None, None], repaired, sym)
        if bool(is_positive_definite(repaired).all()):
            break
        floor = floor * 10.0
    return repaired, changed


def embed_block(cov: Tensor, mask: Tensor) -> Tensor:
    """Embed the masked block of (..., M, M) as `S_AA (+) I` (see module docstring).

    Args:
        cov: (..., M, M); mask: (..., M) bool, True on the coordinates kept.
    """
    m = mask.to(cov.dtype)
    outer = m[..., :, None] * m[..., None, :]
    eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
    return cov * outer + eye * (1.0 - m)[..., None, :]


def masked_inverse(cov: Tensor, mask: Tensor) -> Tensor:
    """`S_AA^{-1}` padded with zeros to (..., M, M); zero where the mask is empty."""
    m = mask.to(cov.dtype)
    chol = cholesky(embed_block(cov, mask), "masked covariance block")
    inv = torch.cholesky_inverse(chol)
    return inv * (m[..., :, None] * m[..., None, :])


def masked_log_prob(x: Tensor, mean: Tensor, cov: Tensor, mask: Tensor) -> Tensor:
    """Log-density of the marginal on the masked coordinates.

    Args:
        x: (..., N, M) points; mean: (..., M); cov: (..., M, M); mask: (..., M) bool.
    Returns:
        (..., N); zero where the mask is empty (the marginal of nothing).
    """
    m = mask.to(x.dtype)
    chol = cholesky(embed_block(cov, mask), "masked covariance block")
    diff = (x - mean[..., None, :]) * m[..., None, :]
    z = torch.linalg.solve_triangular(chol, diff.mT, upper=False).mT
    logdet = 2.0 * torch.log(chol.diagonal(dim1=-2, dim2=-1)).sum(-1)
    k = m.sum(-1)
    return -0.5 * (
        z.square().sum(-1) + (logdet + k * torch.log(x.new_tensor(2 * torch.pi)))[..., None]
    )
