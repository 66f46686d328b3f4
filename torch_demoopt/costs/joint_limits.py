"""Joint limits: cutting rollouts at the limits, a limit-proximity reward, and the rate.

Seed Sec. 3.3.2: "to ensure feasibility the noisy updates can be cut at the joint limits,
as proposed in STOMP"; since the REPS update is a convex combination of the rollouts
(eqs. 3.21-3.22), a mean built from cut rollouts stays inside the (box-shaped) limits.
`clip_to_limits` is that cut. `JointLimitReward` is an addition of ours: a per-step
penalty that grows linearly once a joint comes closer than `margin` to a limit,

    r_t = -weight * sum_d [max(q_d - (hi_d - margin), 0) + max((lo_d + margin) - q_d, 0)] / margin,

so a joint exactly at its limit costs `weight` per step. It pushes the Gaussian itself
inside the limits, which the cut alone cannot do when the optimiser updates from the
uncut samples. Infinite limits (continuous joints) are never active.
"""

from __future__ import annotations

import torch

from torch_demoopt.costs.obstacle import _check_number
from torch_demoopt.errors import UserInputError

__all__ = ["JointLimitReward", "clip_to_limits", "joint_limit_rate", "within_limits"]


def _limits_like(q: torch.Tensor, lower, upper) -> tuple[torch.Tensor, torch.Tensor]:
    lo = torch.as_tensor(lower, dtype=q.dtype, device=q.device)
    hi = torch.as_tensor(upper, dtype=q.dtype, device=q.device)
    D = q.shape[-1] if q.ndim else 0
    if lo.shape != (D,) or hi.shape != (D,):
        raise UserInputError(
            f"joint limits must be (D,) = ({D},) each to match q of shape {tuple(q.shape)}, "
            f"got lower {tuple(lo.shape)} and upper {tuple(hi.shape)}."
        )
    if bool((lo > hi).any()):
        raise UserInputError(
            f"joint limits need lower <= upper, got {lo.tolist()} / {hi.tolist()}."
        )
    return lo, hi


def clip_to_limits(q: torch.Tensor, lower, upper) -> torch.Tensor:
    """Cut joint values at the limits (STOMP, seed Sec. 3.3.2).

    Args:
        q: (..., D) joint values [rad or m].
        lower: (D,) lower limits [same units]; -inf for none.
        upper: (D,) upper limits [same units]; +inf for none.

    Returns:
        (..., D) ``min(max(q, lower), upper)``; gradients pass where q is inside.
    """
    lo, hi = _limits_like(q, lower, upper)
    return torch.minimum(torch.maximum(q, lo), hi)


def within_limits(q: torch.Tensor, lower, upper, atol: float = 0.0) -> torch.Tensor:
    """Whether whole trajectories stay within the limits.

    Args:
        q: (N, T, D) joint trajectories [rad].
        lower, upper: (D,) limits [rad].
        atol: tolerance [rad] outside the limits still counted as inside, >= 0.

    Returns:
        (N,) bool, True where lower - atol <= q[n, t, d] <= upper + atol for all t, d.
    """
    if q.ndim < 2:
        raise UserInputError(f"q must be (N, T, D) trajectories, got shape {tuple(q.shape)}.")
    atol = _check_number(atol, "joint-limit atol", False)
    lo, hi = _limits_like(q, lower, upper)
    ok = (q >= lo - atol) & (q <= hi + atol)
    return ok.reshape(q.shape[0], -1).all(-1)


def joint_limit_rate(q: torch.Tensor, lower, upper, atol: float = 0.0) -> float:
    """Fraction of sample trajectories within the limits at every step and joint.

    Args:
        q: (N, T, D) joint trajectories [rad].
        lower, upper: (D,) limits [rad].
        atol: tolerance [rad], see `within_limits`.
    """
    with torch.no_grad():
        return float(within_limits(q, lower, upper, atol).double().mean())


class JointLimitReward:
    """Per-step penalty for joints closer than `margin` to their limits (module docstring).

    Args:
        lower, upper: (D,) limits [rad]; infinite entries are never penalised.
        margin: width of the penalised band inside each limit [rad], > 0.
        weight: reward per step and joint at the limit [reward units], >= 0.
    """

    def __init__(self, lower, upper, margin: float = 0.05, weight: float = 100.0):
        self.lower = torch.as_tensor(lower, dtype=torch.float64)
        self.upper = torch.as_tensor(upper, dtype=torch.float64)
        if self.lower.ndim != 1 or self.lower.shape != self.upper.shape:
            raise UserInputError("JointLimitReward: lower and upper must both be (D,).")
        self.margin = _check_number(margin, "joint-limit margin", True)
        self.weight = _check_number(weight, "joint-limit weight", False)
        finite = torch.isfinite(self.lower) & torch.isfinite(self.upper)
        if bool((finite & (self.upper - self.lower < 2 * self.margin)).any()):
            raise UserInputError(
                f"joint-limit margin={self.margin} rad is more than half of a joint's range "
                f"(lower {self.lower.tolist()}, upper {self.upper.tolist()}); use a smaller margin."
            )

    def __repr__(self) -> str:
        return f"JointLimitReward(margin={self.margin}, weight={self.weight})"

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """Rewards of every time step.

        Args:
            q: (N, T, D) joint trajectories [rad] (any leading batch shape).

        Returns:
            (N, T) rewards <= 0; 0 where every joint is at least `margin` inside.
        """
        lo, hi = _limits_like(q, self.lower, self.upper)
        m = self.margin
        over = (q - (hi - m)).clamp(min=0) + ((lo + m) - q).clamp(min=0)  # (N, T, D), 0 for inf
        return -self.weight * (over / m).sum(-1)
