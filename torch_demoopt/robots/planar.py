"""Planar two-link arm: batched forward kinematics, inverse kinematics and Jacobian.

This is the robot of the seed's toy example (Sec. 3.3, "drawing a letter"): the task-space
solution is mapped to joints by inverse kinematics (Sec. 3.3.1, Fig. 3.18) and the
joint-space optimisation evaluates forward kinematics in every cost call (Sec. 3.3.2). The
seed gives no kinematic equations; the ones here are the textbook closed forms

    elbow = l1 (cos q1, sin q1)
    tip   = elbow + l2 (cos(q1 + q2), sin(q1 + q2))

with the base at the origin, angles counter-clockwise from the +x axis and q2 measured
relative to the first link. Every function takes any leading batch shape, e.g.
trajectories ``(N, T, 2)``, and keeps it.
"""

from __future__ import annotations

import math

import torch

from torch_demoopt.errors import UserInputError

__all__ = ["Planar2Link"]

_ELBOWS = ("up", "down")


def _as_float_tensor(x) -> torch.Tensor:
    """Tensors keep their float dtype; lists, arrays and integer tensors become float64."""
    if not isinstance(x, torch.Tensor):
        return torch.as_tensor(x, dtype=torch.float64)
    return x if x.is_floating_point() else x.to(torch.float64)


def _check_last_dim(x: torch.Tensor, name: str, what: str) -> None:
    if x.ndim == 0 or x.shape[-1] != 2:
        raise UserInputError(
            f"Planar2Link: {name} must have shape (..., 2) ({what}), got {tuple(x.shape)}. "
            "Put the two coordinates in the last axis."
        )


def _format_indices(mask: torch.Tensor, limit: int = 5) -> str:
    """First few batch indices where ``mask`` is true, as a readable string."""
    idx = torch.nonzero(mask, as_tuple=False)
    shown = ", ".join(str(tuple(int(i) for i in row)) for row in idx[:limit])
    more = f" and {idx.shape[0] - limit} more" if idx.shape[0] > limit else ""
    return f"{shown}{more}"


class Planar2Link:
    """Planar arm with two revolute joints, base at the origin.

    Args:
        l1: length of the first link [m], > 0.
        l2: length of the second link [m], > 0.
        elbow: which of the two IK solutions `ik` returns. ``"up"`` puts the elbow on the
            counter-clockwise (left) side of the line from the base to the target, which
            is ``q2 <= 0``; ``"down"`` puts it on the clockwise side, ``q2 >= 0``. For a
            target to the right of the base (+x), "up" is the elbow above the arm.
        limits: optional ``((lower_q1, lower_q2), (upper_q1, upper_q2))`` joint limits
            [rad]; default ``(-pi, pi)`` for both joints. They are reported by `limits`
            for joint-limit costs; `ik` does not enforce them.
    """

    n_joints = 2

    def __init__(
        self,
        l1: float = 1.0,
        l2: float = 1.0,
        elbow: str = "up",
        limits: tuple[tuple[float, float], tuple[float, float]] | None = None,
    ) -> None:
        for name, value in (("l1", l1), ("l2", l2)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UserInputError(
                    f"Planar2Link: link length {name}={value!r} must be a positive finite "
                    "number in the task's units (the letters' mm, or metres)."
                )
        if elbow not in _ELBOWS:
            raise UserInputError(
                f"Planar2Link: elbow={elbow!r} is not one of {_ELBOWS}; choose 'up' (q2 <= 0) "
                "or 'down' (q2 >= 0)."
            )
        if limits is None:
            limits = ((-math.pi, -math.pi), (math.pi, math.pi))
        try:
            lower = tuple(float(v) for v in limits[0])
            upper = tuple(float(v) for v in limits[1])
        except (TypeError, ValueError, IndexError) as exc:
            raise UserInputError(
                f"Planar2Link: limits={limits!r} must be ((lower_q1, lower_q2), "
                "(upper_q1, upper_q2)) in radians."
            ) from exc
        if (
            len(lower) != 2
            or len(upper) != 2
            or any(lo >= hi for lo, hi in zip(lower, upper, strict=True))
        ):
            raise UserInputError(
                f"Planar2Link: limits={limits!r} must be two pairs (lower, upper) with "
                "lower < upper for each joint, in radians."
            )
        self.l1 = float(l1)
        self.l2 = float(l2)
        self.elbow = elbow
        self._lower = lower
        self._upper = upper

    def __repr__(self) -> str:
        return f"Planar2Link(l1={self.l1}, l2={self.l2}, elbow={self.elbow!r})"

    @property
    def joint_names(self) -> list[str]:
        return ["q1", "q2"]

    @property
    def reach(self) -> tuple[float, float]:
        """(inner, outer) radius [m] of the reachable annulus."""
        return abs(self.l1 - self.l2), self.l1 + self.l2

    @property
    def limits(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint limits as float64 ``(lower (2,), upper (2,))`` [rad]; cast with ``.to(q)``."""
        return (
            torch.tensor(self._lower, dtype=torch.float64),
            torch.tensor(self._upper, dtype=torch.float64),
        )

    def link_positions(self, q: torch.Tensor) -> torch.Tensor:
        """Positions of base, elbow and tip.

        Args:
            q: (..., 2) joint angles [rad].

        Returns:
            (..., 3, 2) points [m], in the order base, elbow, tip.
        """
        q = _as_float_tensor(q)
        _check_last_dim(q, "q", "joint angles [rad]")
        q1, q2 = q[..., 0], q[..., 1]
        q12 = q1 + q2
        elbow = torch.stack([self.l1 * torch.cos(q1), self.l1 * torch.sin(q1)], dim=-1)
        tip = elbow + torch.stack([self.l2 * torch.cos(q12), self.l2 * torch.sin(q12)], dim=-1)
        base = torch.zeros_like(elbow)
        return torch.stack([base, elbow, tip], dim=-2)  # (..., 3, 2)

    def fk(self, q: torch.Tensor) -> torch.Tensor:
        """End-effector (tip) position.

        Args:
            q: (..., 2) joint angles [rad].

        Returns:
            (..., 2) tip position [m].
        """
        return self.link_positions(q)[..., 2, :]

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """Analytic Jacobian d fk / d q.

        Args:
            q: (..., 2) joint angles [rad].

        Returns:
            (..., 2, 2) with ``J[..., i, j] = d tip_i / d q_j`` [m/rad].
        """
        q = _as_float_tensor(q)
        _check_last_dim(q, "q", "joint angles [rad]")
        q1, q2 = q[..., 0], q[..., 1]
        s1, c1 = torch.sin(q1), torch.cos(q1)
        s12, c12 = torch.sin(q1 + q2), torch.cos(q1 + q2)
        row_x = torch.stack([-self.l1 * s1 - self.l2 * s12, -self.l2 * s12], dim=-1)
        row_y = torch.stack([self.l1 * c1 + self.l2 * c12, self.l2 * c12], dim=-1)
        return torch.stack([row_x, row_y], dim=-2)  # (..., 2, 2)

    def ik(self, p: torch.Tensor, elbow: str | None = None) -> torch.Tensor:
        """Analytic inverse kinematics.

        Args:
            p: (..., 2) target tip positions [m].
            elbow: ``"up"`` or ``"down"`` to override the arm's `elbow` choice.

        Returns:
            (..., 2) joint angles [rad], q1 in (-pi, pi], q2 in [-pi, pi].

        Raises:
            UserInputError: if any target lies outside the reachable annulus
                ``|l1 - l2| <= |p| <= l1 + l2``; the message lists the offending batch
                indices. Points within a few machine epsilons of the boundary are
                accepted and projected onto it.
        """
        elbow = self.elbow if elbow is None else elbow
        if elbow not in _ELBOWS:
            raise UserInputError(f"Planar2Link.ik: elbow={elbow!r} is not one of {_ELBOWS}.")
        p = _as_float_tensor(p)
        _check_last_dim(p, "p", "target positions [m]")
        x, y = p[..., 0], p[..., 1]
        r2 = x * x + y * y
        l1, l2 = self.l1, self.l2
        inner, outer = self.reach
        # Slack for points produced by fk and fed back: a few ulps of the outer radius.
        tol = 64.0 * torch.finfo(p.dtype).eps * outer
        r = torch.sqrt(r2)
        bad = (r > outer + tol) | (r < inner - tol) | ~torch.isfinite(r)
        if bool(bad.any()):
            where = _format_indices(bad) if p.ndim > 1 else "(the single point)"
            first = r[bad].flatten()[0].item()
            raise UserInputError(
                f"Planar2Link.ik: {int(bad.sum())} target point(s) unreachable, at batch "
                f"index {where}; e.g. |p| = {first:.6g} m, but the arm reaches only "
                f"{inner:.6g} m <= |p| <= {outer:.6g} m (l1={l1}, l2={l2}). Scale or shift the "
                "targets into the workspace, or use longer links."
            )
        c2 = ((r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0)
        s2 = torch.sqrt((1.0 - c2 * c2).clamp_min(0.0))
        if elbow == "up":
            s2 = -s2
        q2 = torch.atan2(s2, c2)
        q1 = torch.atan2(y, x) - torch.atan2(l2 * s2, l1 + l2 * c2)
        # Wrap q1 into (-pi, pi]; the subtraction above can leave it in (-2 pi, 2 pi).
        q1 = torch.atan2(torch.sin(q1), torch.cos(q1))
        return torch.stack([q1, q2], dim=-1)
