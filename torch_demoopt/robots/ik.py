"""Inverse kinematics of whole trajectories: task-space demos and results to joint space.

Seed Sec. 3.3 (Figs. 3.13, 3.18, 3.19) and 4.3: demonstrations are recorded as
end-effector positions and turned into joint trajectories by inverse kinematics, both
before a joint-space optimisation and after a task-space one. The seed fixes the
orientation and optimises x, y, z; here the orientation is free by default (position-only
IK, 3 equations for D unknowns) and can be fixed with an ``orientation`` target.

`KinematicChain`: damped least squares (Levenberg-Marquardt) on the geometric Jacobian,

    dq = J^T (J J^T + lambda^2 I)^-1 e,    q <- clip(q + dq, lower, upper),

with a per-target damping lambda that shrinks after a step that lowers the error and
grows (step rejected) after one that does not; joints held at a limit whose step points
outwards drop out of the step (their Jacobian column is zeroed) so the others can still
move, and no joint moves more than `max_step` per iteration (a trust region, which keeps
the first steps from a singular start from throwing joints against their limits). The
error ``e`` is the position error [m], stacked with ``orientation_weight`` times the
rotation vector of R_target R^T when an orientation is given. All K trajectories are
solved as one batch, one time step after the other: t = 0 from the nominal configuration
``q0``, every later step from the previous step's solution (warm start), which keeps the
joint trajectories continuous and on one IK branch. A trajectory whose sweep gets stuck
(a joint run into its limit) is re-solved as a whole from random starts; see `IKResult`.

Whole-arm-aware IK (`ClearanceIK`, `clearance_posture`; issue 15): position-only IK leaves a
redundant arm's null space free, and plain DLS fills it with the smallest change from q0,
which in clutter can put the forearm into an obstacle far from the hand. With a
`ClearanceIK`, every solved point is moved inside that null space towards a sphere
clearance goal, and the first point's posture is searched from many starts in one batch.

`Planar2Link`: the closed form `Planar2Link.ik` for the arm's elbow choice, targets outside
the reachable annulus projected onto it (the residual then reports the distance), and q1
unwrapped along time (adding 2 pi where that stays within the limits) for continuity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots.chain import KinematicChain
from torch_demoopt.robots.planar import Planar2Link

__all__ = [
    "ClearanceIK",
    "IKResult",
    "clearance_posture",
    "clearance_postures",
    "ik_trajectories",
    "nominal_configuration",
    "solve_ik",
]


@dataclass
class IKResult:
    """What `ik_trajectories` returns; unpacks as ``q, residual = result``.

    q: (K, T, D) joint trajectories [rad], inside the joint limits.
    residual: (K, T) end-effector position error |fk(q) - target| [m].
    rotation_residual: (K, T) angle between reached and target orientation [rad], or
        None without an orientation target.
    iterations: (T,) DLS iterations used per time step (0 for the planar closed form).
    restarted: (K,) bool, trajectories not solved from q0: the sweep from q0 got stuck
        and they were re-solved from random starts. When only some are, all are re-solved
        from the first point of a restarted one (one branch for all) if that succeeds;
        otherwise the flagged ones may lie on another IK branch than the rest.
    clearance: (K, T) smallest sphere clearance of each posture [m] (with a
        `ClearanceIK` only, else None).
    """

    q: torch.Tensor
    residual: torch.Tensor
    rotation_residual: torch.Tensor | None = None
    iterations: torch.Tensor | None = None
    restarted: torch.Tensor | None = None
    clearance: torch.Tensor | None = None

    def __iter__(self):
        return iter((self.q, self.residual))

    @property
    def max_residual(self) -> float:
        """Largest position error over all points [m] (``ik_max_error``)."""
        return float(self.residual.max()) if self.residual.numel() else 0.0

    def worst(self) -> tuple[int, int, float]:
        """(trajectory index k, time step t, residual [m]) of the largest position error."""
        flat = int(self.residual.argmax())
        k, t = divmod(flat, self.residual.shape[1])
        return k, t, float(self.residual[k, t])


def nominal_configuration(robot, dtype=torch.float64, device=None) -> torch.Tensor:
    """(D,) middle of the joint limits [rad] (0 for unlimited joints): the default IK start."""
    lo, hi = robot.limits
    lo, hi = lo.to(dtype=dtype, device=device), hi.to(dtype=dtype, device=device)
    finite = torch.isfinite(lo) & torch.isfinite(hi)
    return torch.where(finite, (lo + hi) / 2, torch.zeros_like(lo))


def _rotvec(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors (axis * angle)."""
    w = torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    s = 0.5 * w.norm(dim=-1)  # sin(angle)
    c = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)  # cos(angle)
    angle = torch.atan2(s, c)
    # angle / sin(angle) -> 1 as angle -> 0; near pi the vector w vanishes and the
    # direction is recovered from the symmetric part (rare for IK steps).
    factor = torch.where(s > 1e-9, angle / s.clamp(min=1e-300), torch.ones_like(s))
    out = 0.5 * factor.unsqueeze(-1) * w
    near_pi = (s <= 1e-6) & (c < 0)
    if bool(near_pi.any()):
        B = 0.5 * (R + R.transpose(-1, -2)) + torch.eye(3, dtype=R.dtype, device=R.device)
        col = B.diagonal(dim1=-2, dim2=-1).argmax(-1)
        axis = torch.gather(B, -1, col[..., None, None].expand(*B.shape[:-1], 1)).squeeze(-1)
        axis = axis / axis.norm(dim=-1, keepdim=True).clamp(min=1e-300)
        out = torch.where(near_pi.unsqueeze(-1), math.pi * axis, out)
    return out


def _pose_error(T, target_pos, target_rot, w_rot):
    """(B, 4, 4) end-effector poses -> (error (B, m), its norm (B,), rotation error or None)."""
    e = target_pos - T[:, :3, 3]  # (B, 3)
    if target_rot is None:
        return e, e.norm(dim=-1), None
    er = _rotvec(target_rot @ T[:, :3, :3].transpose(-1, -2))  # (B, 3) in the base frame
    full = torch.cat([e, w_rot * er], dim=-1)  # (B, 6)
    return full, full.norm(dim=-1), er.norm(dim=-1)


def _error(chain, q, target_pos, target_rot, w_rot):
    return _pose_error(chain.kernel(q)[:, -1], target_pos, target_rot, w_rot)


def solve_ik(
    chain: KinematicChain,
    target_pos: torch.Tensor,
    q_init: torch.Tensor,
    target_rot: torch.Tensor | None = None,
    tol: float = 1e-7,
    rot_tol: float = 1e-6,
    max_iters: int = 100,
    damping: float = 1e-2,
    orientation_weight: float = 0.3,
    max_step: float = 0.3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, int]:
    """Batched damped-least-squares IK from given starts (see the module docstring).

    Args:
        chain: the robot.
        target_pos: (B, 3) end-effector positions [m] in the base frame.
        q_init: (B, D) start configurations [rad]; clipped into the limits first.
        target_rot: (B, 3, 3) end-effector orientations R_base_ee, or None (free).
        tol: position error at which a target counts as solved [m].
        rot_tol: rotation error at which it counts as solved [rad] (with target_rot).
        max_iters: iteration cap.
        damping: initial lambda [m]; adapted per target.
        orientation_weight: metres of error per radian of rotation error [m/rad].
        max_step: largest change of any joint in one iteration [rad] (a trust region).

    Returns:
        q (B, D) [rad], position residual (B,) [m], rotation residual (B,) [rad] or None,
        iterations used.
    """
    q, pos_err, rerr, it, _ = _solve(
        chain,
        target_pos,
        q_init,
        target_rot,
        tol,
        rot_tol,
        max_iters,
        damping,
        orientation_weight,
        max_step,
    )
    return q, pos_err, rerr, it


def _solve(
    chain,
    target_pos,
    q_init,
    target_rot=None,
    tol=1e-7,
    rot_tol=1e-6,
    max_iters=100,
    damping=1e-2,
    orientation_weight=0.3,
    max_step=0.3,
):
    """`solve_ik`, returning also the (B, 6, D) Jacobian at the solution."""
    lo, hi = chain.limits
    lo, hi = lo.to(q_init), hi.to(q_init)
    q = torch.minimum(torch.maximum(q_init, lo), hi)
    B, D = q.shape
    m = 3 if target_rot is None else 6
    lam = torch.full((B,), float(damping), dtype=q.dtype, device=q.device)
    lam_min, lam_max = 1e-9, 1e3
    eye = torch.eye(m, dtype=q.dtype, device=q.device)
    # one forward pass gives the error and the Jacobian at a point (`pose_jacobian`); the
    # Jacobian at q is kept alongside q
    T, Jq = chain.kernel.pose_jacobian(q)
    e, err, rerr = _pose_error(T, target_pos, target_rot, orientation_weight)
    pos_err = e[:, :3].norm(dim=-1)
    stall = torch.zeros(B, dtype=torch.long, device=q.device)
    it = 0
    for it in range(1, max_iters + 1):  # noqa: B007 - reported
        done = pos_err <= tol
        if rerr is not None:
            done &= rerr <= rot_tol
        # a target that has not improved for 10 iterations sits in a local minimum (at a
        # limit or a singularity): stop spending iterations on it
        if bool((done | (stall >= 10)).all()):
            it -= 1
            break
        J = Jq[:, :m]  # (B, m, D) rows [v; w]
        if target_rot is not None:
            J = torch.cat([J[:, :3], orientation_weight * J[:, 3:]], dim=1)
        for _ in range(2):  # the second pass drops joints pushed against a limit
            JJ = J @ J.transpose(-1, -2)  # (B, m, m)
            # lam^2 >= 1e-18 vanishes against J J^T of order 1 when joints at their limits
            # leave J rank-deficient (measured: a sample of d in setting A made the solve
            # singular); a floor relative to J J^T's scale keeps A invertible
            floor = 1e-12 * JJ.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(1e-30)
            A = JJ + (lam**2 + floor)[:, None, None] * eye  # (B, m, m)
            dq = (J.transpose(-1, -2) @ torch.linalg.solve(A, e.unsqueeze(-1))).squeeze(-1)
            blocked = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))  # (B, D)
            if not bool(blocked.any()):
                break
            J = J * (~blocked).unsqueeze(1).to(J.dtype)
        # trust region: from a singular start the first DLS steps can be huge and throw
        # joints against their limits, where the solver then gets stuck
        big = dq.abs().amax(-1, keepdim=True) / max_step
        dq = torch.where(big > 1, dq / big, dq)
        q_new = torch.minimum(torch.maximum(q + dq, lo), hi)
        T_new, J_new = chain.kernel.pose_jacobian(q_new)
        e_new, err_new, rerr_new = _pose_error(T_new, target_pos, target_rot, orientation_weight)
        better = (err_new < err) & ~done  # (B,)
        stall = torch.where(better & (err - err_new > 1e-9 * err), 0, stall + 1)
        b1 = better.unsqueeze(-1)
        q = torch.where(b1, q_new, q)
        Jq = torch.where(b1[:, :, None], J_new, Jq)
        e = torch.where(b1, e_new, e)
        err = torch.where(better, err_new, err)
        if rerr is not None:
            rerr = torch.where(better, rerr_new, rerr)
        pos_err = e[:, :3].norm(dim=-1)
        lam = torch.where(better, (lam * 0.3).clamp(min=lam_min), (lam * 4.0).clamp(max=lam_max))
    return q, pos_err, rerr, it, Jq


def _check_positions(positions, dim: int) -> torch.Tensor:
    if not isinstance(positions, torch.Tensor):
        positions = torch.as_tensor(positions, dtype=torch.float64)
    if not positions.is_floating_point():
        positions = positions.to(torch.float64)
    if positions.ndim != 3 or positions.shape[-1] != dim:
        raise UserInputError(
            f"IK targets must be (K, T, {dim}) end-effector positions [m], got shape "
            f"{tuple(positions.shape)}."
        )
    if not bool(torch.isfinite(positions).all()):
        bad = (~torch.isfinite(positions)).any(-1).nonzero()[0].tolist()
        raise UserInputError(
            f"IK targets contain NaN or inf (first at trajectory {bad[0]}, step {bad[1]})."
        )
    return positions


def _start(robot, q0, K: int, like: torch.Tensor) -> torch.Tensor:
    D = robot.n_joints
    if q0 is None:
        q0 = nominal_configuration(robot, like.dtype, like.device)
    q0 = torch.as_tensor(q0, dtype=like.dtype, device=like.device)
    if q0.shape == (D,):
        q0 = q0.expand(K, D)
    if q0.shape != (K, D):
        raise UserInputError(
            f"IK start q0 must be ({D},) or ({K}, {D}) joint angles [rad], got {tuple(q0.shape)}."
        )
    return q0.clone()


def ik_trajectories(
    robot,
    positions: torch.Tensor,
    q0: torch.Tensor | None = None,
    orientation: torch.Tensor | None = None,
    tol: float = 1e-7,
    max_iters: int = 50,
    first_max_iters: int = 500,
    damping: float = 1e-2,
    orientation_weight: float = 0.3,
    elbow: str | None = None,
    restarts: int = 16,
    generator: torch.Generator | None = None,
    clearance: ClearanceIK | None = None,
) -> IKResult:
    """Joint trajectories reaching end-effector positions, warm-started along time.

    Args:
        robot: `KinematicChain` (DLS) or `Planar2Link` (closed form).
        positions: (K, T, 3) targets [m] in the robot's base frame ((K, T, 2) planar).
        q0: (D,) or (K, D) start of t = 0 [rad]; default `nominal_configuration` (chain) /
            used only to pick the 2 pi branch of q1 (planar).
        orientation: chain only: (3, 3), (K, 3, 3) or (K, T, 3, 3) end-effector
            orientation R_base_ee to hold; default free.
        tol: chain: position error at which a point counts as solved [m].
        max_iters: chain: DLS iterations per later time step.
        first_max_iters: chain: DLS iterations for t = 0 (from the nominal start).
        damping: chain: initial DLS damping [m].
        orientation_weight: chain: metres of error per radian of orientation error.
        elbow: planar only: ``"up"``/``"down"``, default the arm's own choice.
        restarts: chain: random starts (uniform within the limits) tried for the t = 0
            targets that the start from q0 leaves above 1e3 * tol (stuck at a singularity
            or a limit), and for whole trajectories with a later point above 1e3 * tol
            (each re-solved along time from each start; the sweep with the smallest worst
            error is kept, see `IKResult.restarted`). 0 disables.
        generator: randomness of the restarts (default: a fixed seed, so results repeat).
        clearance: chain, position targets only: choose the first posture and the null
            space of every point by whole-arm clearance (`ClearanceIK`); a sweep that
            gets stuck falls back to the plain one.

    Returns:
        `IKResult` with q (K, T, D) within the limits and residual (K, T) [m].
    """
    if isinstance(robot, Planar2Link):
        if orientation is not None:
            raise UserInputError("the planar 2-link arm has no orientation to hold; drop it.")
        return _planar_ik(robot, _check_positions(positions, 2), q0, elbow)
    if not isinstance(robot, KinematicChain):
        raise UserInputError(
            f"IK needs a KinematicChain or Planar2Link, got {type(robot).__name__}."
        )
    if elbow is not None:
        raise UserInputError("elbow= applies to the planar 2-link arm only.")
    p = _check_positions(positions, 3)
    K, T, _ = p.shape
    rot = None
    if orientation is not None:
        rot = torch.as_tensor(orientation, dtype=p.dtype, device=p.device)
        if rot.shape == (3, 3):
            rot = rot.expand(K, T, 3, 3)
        elif rot.shape == (K, 3, 3):
            rot = rot[:, None].expand(K, T, 3, 3)
        if rot.shape != (K, T, 3, 3):
            raise UserInputError(
                f"orientation must be (3, 3), ({K}, 3, 3) or ({K}, {T}, 3, 3) rotation "
                f"matrices, got {tuple(rot.shape)}."
            )
    kw = dict(tol=tol, damping=damping, orientation_weight=orientation_weight)
    sweep = dict(max_iters=max_iters, first_max_iters=first_max_iters, kw=kw)
    if generator is None and (restarts > 0 or clearance is not None):
        generator = torch.Generator(device=p.device).manual_seed(0)
    if clearance is not None:
        if rot is not None:
            raise UserInputError(
                "clearance-aware IK moves the arm in the null space of the position task; "
                "it cannot hold an orientation as well: drop orientation= or clearance=."
            )
        q, r = _clear_sweep(
            robot,
            p,
            _start(robot, q0, K, p),
            clearance,
            generator,
            max_iters,
            first_max_iters,
            tol,
        )
        if float(r.max()) <= 1e3 * tol:
            with torch.no_grad():
                c = clearance.clearance(q.reshape(K * T, -1)).amin(-1).reshape(K, T)
            return IKResult(
                q=q,
                residual=r,
                clearance=c,
                restarted=torch.zeros(K, dtype=torch.bool, device=p.device),
            )
    q, r, rr, iters = _sweep(robot, p, rot, _start(robot, q0, K, p), restarts, generator, **sweep)
    restarted = torch.zeros(K, dtype=torch.bool, device=p.device)
    # a warm-started sweep can run a joint into its limit and get stuck there for the rest
    # of the path (e.g. A1 wound the long way round); re-run such trajectories from random
    # starts and keep the sweep with the smallest worst error, which stays continuous
    bad = (r.amax(1) > 1e3 * tol).nonzero().squeeze(-1)
    if restarts > 0 and bad.numel():
        n = bad.numel()
        starts = _random_starts(robot, n * restarts, generator, p)
        pb = p[bad].repeat_interleave(restarts, 0)
        rb = None if rot is None else rot[bad].repeat_interleave(restarts, 0)
        qn, rn, rrn, _ = _sweep(robot, pb, rb, starts, 0, generator, **sweep)
        worst = rn.amax(1).reshape(n, restarts)  # (n, R)
        best = worst.argmin(-1)
        pick = torch.arange(n, device=p.device) * restarts + best
        take = worst.min(-1).values < r[bad].amax(1)
        sel, src = bad[take], pick[take]
        q, r = q.clone(), r.clone()
        q[sel], r[sel] = qn[src], rn[src]
        if rr is not None:
            rr = rr.clone()
            rr[sel] = rrn[src]
        restarted[sel] = True
        if bool(restarted.any()) and not bool(restarted.all()):
            # mixed branches make a useless joint-space distribution: try to put every
            # trajectory on the restarted one's branch by starting all from its first point
            k = int(restarted.nonzero()[0])
            start = q[k, 0].expand(K, -1)
            qa, ra, rra, _ = _sweep(robot, p, rot, start, 0, generator, **sweep)
            if float(ra.max()) <= 1e3 * tol:
                q, r, rr = qa, ra, rra
                restarted[:] = True
    return IKResult(q=q, residual=r, rotation_residual=rr, iterations=iters, restarted=restarted)


def _random_starts(chain, n: int, generator, like: torch.Tensor) -> torch.Tensor:
    """(n, D) configurations uniform within the limits ([-pi, pi] where unlimited)."""
    lo, hi = chain.limits
    lo, hi = lo.to(like), hi.to(like)
    lo_f = torch.where(torch.isfinite(lo), lo, torch.full_like(lo, -math.pi))
    hi_f = torch.where(torch.isfinite(hi), hi, torch.full_like(hi, math.pi))
    u = torch.rand(n, lo.shape[0], generator=generator, dtype=like.dtype, device=like.device)
    return lo_f + (hi_f - lo_f) * u


def _sweep(chain, p, rot, q, restarts, generator, max_iters, first_max_iters, kw):
    """Solve (K, T) targets one time step after the other, each from the previous solution."""
    qs, res, rres, iters = [], [], [], []
    for t in range(p.shape[1]):
        rot_t = None if rot is None else rot[:, t]
        q, r, rr, n = solve_ik(
            chain, p[:, t], q, rot_t, max_iters=first_max_iters if t == 0 else max_iters, **kw
        )
        if t == 0 and restarts > 0:
            q, r, rr = _restart(
                chain, p[:, 0], rot_t, q, r, rr, restarts, generator, first_max_iters, kw
            )
        qs.append(q)
        res.append(r)
        rres.append(rr)
        iters.append(n)
    rres = None if rot is None else torch.stack(rres, dim=1)
    return torch.stack(qs, dim=1), torch.stack(res, dim=1), rres, torch.tensor(iters)


def _restart(chain, target, rot, q, r, rr, restarts, generator, max_iters, kw):
    """Retry badly solved targets from random starts; keep each target's best solution."""
    bad = (r > 1e3 * kw["tol"]).nonzero().squeeze(-1)
    if bad.numel() == 0:
        return q, r, rr
    n = bad.numel()
    starts = _random_starts(chain, n * restarts, generator, q)  # (n * R, D)
    tgt = target[bad].repeat_interleave(restarts, 0)
    rot_b = None if rot is None else rot[bad].repeat_interleave(restarts, 0)
    qn, rn, rrn, _ = solve_ik(chain, tgt, starts, rot_b, max_iters=max_iters, **kw)
    score = rn if rrn is None else rn + kw["orientation_weight"] * rrn
    best = score.reshape(n, restarts).argmin(-1)  # (n,)
    pick = torch.arange(n, device=q.device) * restarts + best
    old = r[bad] if rr is None else r[bad] + kw["orientation_weight"] * rr[bad]
    take = score[pick] < old
    q, r = q.clone(), r.clone()
    q[bad[take]] = qn[pick[take]]
    r[bad[take]] = rn[pick[take]]
    if rr is not None:
        rr = rr.clone()
        rr[bad[take]] = rrn[pick[take]]
    return q, r, rr


def _planar_ik(arm: Planar2Link, p: torch.Tensor, q0, elbow) -> IKResult:
    K, T, _ = p.shape
    inner, outer = arm.reach
    r = p.norm(dim=-1, keepdim=True)  # (K, T, 1)
    # project unreachable targets radially onto the annulus; the residual reports it
    r_in = r.clamp(min=inner, max=outer)
    safe = torch.where(r > 0, p / r.clamp(min=1e-300), p.new_tensor([1.0, 0.0]))
    target = torch.where((r > outer) | (r < inner), safe * r_in, p)
    q = arm.ik(target, elbow=elbow)  # (K, T, 2), q1 in (-pi, pi]
    lo, hi = arm.limits
    lo, hi = lo.to(q), hi.to(q)
    prev = _start(arm, q0, K, p)[:, 0]  # (K,)
    two_pi = 2 * math.pi
    q1 = q[..., 0].clone()
    for t in range(T):
        cand = q1[:, t, None] + two_pi * q.new_tensor([-1.0, 0.0, 1.0])  # (K, 3)
        ok = (cand >= lo[0]) & (cand <= hi[0])
        dist = (cand - prev[:, None]).abs() + torch.where(ok, 0.0, math.inf)
        pick = dist.argmin(-1, keepdim=True)
        chosen = cand.gather(-1, pick).squeeze(-1)
        q1[:, t] = torch.where(ok.any(-1), chosen, q1[:, t])
        prev = q1[:, t]
    q = torch.stack([q1, q[..., 1]], dim=-1)
    q = torch.minimum(torch.maximum(q, lo), hi)
    residual = (arm.fk(q) - p).norm(dim=-1)
    return IKResult(
        q=q,
        residual=residual,
        iterations=torch.zeros(T, dtype=torch.long),
        restarted=torch.zeros(K, dtype=torch.bool, device=p.device),
    )


# ------------------------------------------------------------- whole-arm-aware IK (issue 15)


@dataclass
class ClearanceIK:
    """How `ik_trajectories` uses the arm's null space to keep the whole arm clear.

    Position-only IK of a 7-joint arm leaves four joints free. Plain DLS fills them with
    the smallest change from the start, which in a cluttered scene can put the forearm
    into an obstacle the hand is far from (pick-and-place D: every demo's grasp posture
    had its forearm 5 cm inside the turned box). With a `ClearanceIK`, each solved point
    is then moved inside the null space of the position task (the hand stays where it
    is) to lower

        f(q) = sum_p tau softplus((goal - c_p(q)) / tau)            (sphere p too close)
               + sum_i max(limit_margin - m_i(q), 0)^2                (joint i near a limit)
               + (continuity / 2) |q - q_prev|^2                      (t > 0: stay near t-1)

    with c_p the clearance of sphere p (`clearance`) and m_i the distance of joint i to
    its nearer limit. Steps are projected on the null space, normalised to at most `step`
    rad, re-solved onto the target by DLS and kept only when f falls (a backtracking
    line search per point). The first point is searched from `starts` random
    configurations as well as from q0, in one batch (`clearance_postures`); every
    trajectory then starts from the chosen posture, so that all demos lie on one branch.

    clearance: (B, D) joint angles [rad] -> (B, P) clearance of every sphere [m]
        (`costs.robot_obstacle.robot_clearance` with the scene's distance field in the
        base frame); differentiable in q.
    goal: clearance the hinge aims for [m] (beyond it the softplus keeps only a weak pull,
        which the continuity term outweighs).
    tau: softness of the hinge [m].
    continuity: weight of the step from the previous time step [1/rad^2 in units of f].
    limit_margin: band inside the joint limits that costs [rad].
    iterations: line-search steps per point (the first point: 3x).
    step: largest joint change of one step [rad].
    starts: random starts of the first point's search.
    screen: descent steps after which `clearance_postures` narrows the candidates.
    keep: candidates per target that descend past the screen.
    distance_cost: clearance one radian away from the seed posture must gain to be
        chosen in `clearance_postures` [m/rad].
    """

    clearance: object
    goal: float = 0.06
    tau: float = 0.005
    continuity: float = 2.0
    limit_margin: float = 0.15
    iterations: int = 30
    step: float = 0.05
    starts: int = 256
    screen: int = 15
    keep: int = 16
    distance_cost: float = 0.02

    def objective(self, chain, q, q_ref):
        """(B, D) [rad] -> (f (B,), smallest sphere clearance (B,) [m])."""
        c = self.clearance(q)  # (B, P)
        f = (self.tau * torch.nn.functional.softplus((self.goal - c) / self.tau)).sum(-1)
        lo, hi = chain.limits
        m = torch.minimum(q - lo.to(q), hi.to(q) - q)
        f = f + (torch.relu(self.limit_margin - m) ** 2).sum(-1)
        if q_ref is not None:
            f = f + 0.5 * self.continuity * ((q - q_ref) ** 2).sum(-1)
        return f, c.amin(-1)


def _objective_grad(chain, how: ClearanceIK, q, q_ref):
    """(f (B,), df/dq (B, D)) of `how.objective`."""
    with torch.enable_grad():
        qq = q.detach().requires_grad_(True)
        f, _ = how.objective(chain, qq, q_ref)
        (g,) = torch.autograd.grad(f.sum(), qq)
    return f.detach(), g


def _null_space_descent(chain, target, q, how: ClearanceIK, q_ref, iterations, tol):
    """Lower `how.objective` of (B, D) solutions of (B, 3) targets inside the null space."""
    lo, hi = chain.limits
    lo, hi = lo.to(q), hi.to(q)
    B, D = q.shape
    eye = torch.eye(D, dtype=q.dtype, device=q.device)
    eye3 = torch.eye(3, dtype=q.dtype, device=q.device)
    alpha = torch.full((B,), how.step, dtype=q.dtype, device=q.device)
    # the objective, its gradient and the Jacobian are carried along with q: an accepted
    # point's come from its own evaluation (one forward pass each, not three)
    f, g = _objective_grad(chain, how, q, q_ref)
    J = chain.kernel.jacobian(q)[:, :3]  # (B, 3, D) position rows
    for _ in range(iterations):
        JJ = J @ J.transpose(-1, -2) + 1e-9 * eye3
        N = eye - J.transpose(-1, -2) @ torch.linalg.solve(JJ, J)  # (B, D, D) projector
        d = -(N @ g.unsqueeze(-1)).squeeze(-1)
        d = d / d.abs().amax(-1, keepdim=True).clamp_min(1e-12)
        q_new = torch.minimum(torch.maximum(q + alpha[:, None] * d, lo), hi)
        q_new, r, _, _, J_new = _solve(chain, target, q_new, tol=tol, max_iters=20)
        f_new, g_new = _objective_grad(chain, how, q_new, q_ref)
        ok = (f_new < f - 1e-12) & (r <= max(10 * tol, 1e-6))
        q = torch.where(ok[:, None], q_new, q)
        f = torch.where(ok, f_new, f)
        g = torch.where(ok[:, None], g_new, g)
        J = torch.where(ok[:, None, None], J_new[:, :3], J)
        alpha = torch.where(ok, (alpha * 1.5).clamp(max=how.step), alpha * 0.5)
        if float(alpha.max()) < 1e-4:
            break
    return q


def clearance_posture(
    chain: KinematicChain,
    target: torch.Tensor,
    q_seed: torch.Tensor,
    how: ClearanceIK,
    generator: torch.Generator | None = None,
    tol: float = 1e-7,
    max_iters: int = 100,
    max_jump: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The clearest posture reaching one position (`clearance_postures` of one target).

    Args:
        chain, how, generator, tol, max_iters, max_jump: as in `clearance_postures`.
        target: (3,) end-effector position [m], base frame.
        q_seed: (D,) configuration to stay near [rad].

    Returns:
        q (D,) [rad], its smallest sphere clearance () [m], its position residual () [m],
        and the largest smallest-clearance of all postures searched () [m].
    """
    q, clear, res, best = clearance_postures(
        chain, target.reshape(1, 3), q_seed.reshape(1, -1), how, generator, tol, max_iters, max_jump
    )
    return q[0], clear[0], res[0], best[0]


def clearance_postures(
    chain: KinematicChain,
    targets: torch.Tensor,
    q_seed: torch.Tensor,
    how: ClearanceIK,
    generator: torch.Generator | None = None,
    tol: float = 1e-7,
    max_iters: int = 100,
    max_jump: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The clearest posture reaching each of G positions, searched from many starts in one
    batch.

    IK of every target from its seed and from the same ``how.starts`` random
    configurations, each solution then moved in the null space (`ClearanceIK`). The
    posture with the best score wins:

        score = min(c, how.goal) - how.distance_cost * |q - q_seed|

    with c its smallest sphere clearance (beyond ``how.goal`` enough is enough), among
    those at least ``how.limit_margin / 3`` inside every joint limit. So the search keeps
    the seed's branch where that branch is clear, and pays for a jump to another branch
    only with clearance (1 rad of joint change against ``distance_cost`` metres): a far
    clear branch makes the conditioned ProMP swing through its joint limits (measured).
    After ``how.screen`` descent steps only the ``how.keep`` best-scoring candidates of
    each target, its seed's own among them, descend further: the others' scores no longer
    change the choice (measured on the pick-and-place boxes, docs/design-notes.md).

    Args:
        chain: the robot.
        targets: (G, 3) end-effector positions [m], base frame.
        q_seed: (D,) or (G, D) configurations to stay near [rad].
        how: the clearance objective.
        generator: randomness of the starts.
        tol, max_iters: of the DLS solves from the starts (a start that has not reached its
            target in `max_iters` iterations is dropped).
        max_jump: consider only postures within this joint distance of the seed [rad]
            (Euclidean over the joints), and the seed's own descended posture (when the
            seed reaches the target); None: any. Where no posture qualifies, the one
            nearest the seed is returned.

    Returns:
        q (G, D) [rad], their smallest sphere clearance (G,) [m], their position residuals
        (G,) [m], and for each target the largest smallest-clearance of all postures
        searched (G,) [m] (> 0: some posture reaching the target keeps the whole arm
        clear, even if not the chosen one).
    """
    if how.keep < 1 or how.screen < 0:
        raise UserInputError(
            f"ClearanceIK: keep={how.keep} must be >= 1 and screen={how.screen} >= 0."
        )
    if generator is None:
        generator = torch.Generator(device=targets.device).manual_seed(0)
    G = targets.shape[0]  # noqa: N806
    if G == 0:
        empty = targets.new_zeros(0)
        return targets.new_zeros(0, chain.n_joints), empty, empty, empty
    seeds = q_seed.reshape(-1, q_seed.shape[-1]).expand(G, -1)  # (G, D)
    starts = _random_starts(chain, how.starts, generator, seeds)  # (S, D), one set for all
    S1 = how.starts + 1  # noqa: N806
    cand = torch.cat([seeds[:, None], starts[None].expand(G, -1, -1)], 1).reshape(G * S1, -1)
    group = torch.arange(G, device=targets.device).repeat_interleave(S1)  # (G * S1,)
    cand, r, _, _ = solve_ik(chain, targets[group], cand, tol=tol, max_iters=max_iters)
    r = r.reshape(G, S1)
    thresh = r.amin(-1, keepdim=True).clamp_min(max(10 * tol, 1e-6))
    solved = (r <= thresh).reshape(-1)
    slot = torch.arange(G * S1, device=targets.device) % S1  # 0: the seed's own
    lo, hi = chain.limits
    lo, hi = lo.to(cand), hi.to(cand)

    def scores(q, g, own):
        with torch.no_grad():
            _, c = how.objective(chain, q, None)
        inside = torch.minimum(q - lo, hi - q).amin(-1)  # (C,) [rad]
        jump = (q - seeds[g]).norm(dim=-1)
        score = c.clamp(max=how.goal) - how.distance_cost * jump
        ok = inside >= how.limit_margin / 3
        if max_jump is not None:
            ok &= jump <= max_jump
        # the others rank below every qualified posture, nearest to the seed first
        return torch.where(ok | own, score, -1e3 - jump), c

    keep = torch.nonzero(solved).reshape(-1)
    cand, group = cand[keep], group[keep]
    own = slot[keep] == 0  # the seed's own posture (if it solved) always competes
    # each candidate stays near its own IK solution (the continuity term): the hinge's soft
    # tail would otherwise let the descent wander far through the null space (measured: a
    # Huber hinge without it moved B's goal postures so far that the conditioned ProMPs'
    # jerk ratio rose from 2-4 to 9-24)
    ref = cand.clone()
    total = 3 * how.iterations
    screen = min(how.screen, total)
    cand = _null_space_descent(chain, targets[group], cand, how, ref, screen, tol)
    score, c = scores(cand, group, own)
    best = torch.full((G,), -math.inf, dtype=c.dtype, device=c.device)
    best = best.scatter_reduce(0, group, c, "amax")
    if total > screen:
        order, rank = _ranked(group, score.masked_fill(own, math.inf))
        kept = order[rank < how.keep].sort().values  # in their order, target by target
        cand, group, own, ref = cand[kept], group[kept], own[kept], ref[kept]
        cand = _null_space_descent(chain, targets[group], cand, how, ref, total - screen, tol)
        score, c = scores(cand, group, own)
        best = best.scatter_reduce(0, group, c, "amax")
    order, rank = _ranked(group, score)
    pick = order[rank == 0]  # (G,) the best of each target
    res = _error(chain, cand[pick], targets, None, 0.0)[1]
    return cand[pick], c[pick], res, best


def _ranked(group: torch.Tensor, score: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(C,) target of each candidate (sorted) and its score -> the candidates ordered target
    by target, best score first within each (ties in their order), and the rank of each
    there (0: its target's best)."""
    order = score.argsort(descending=True, stable=True)
    order = order[group[order].argsort(stable=True)]
    g = group[order]
    rank = torch.arange(g.numel(), device=g.device) - torch.searchsorted(g, g)
    return order, rank


def _clear_start(chain, target, q, how: ClearanceIK, generator, max_iters, tol):
    """(K, 3) first points, (K, D) their solutions from q0 -> (K, D) one clear branch."""
    K, D = q.shape
    best, _, _, _ = clearance_posture(chain, target.mean(0), q[0], how, generator, tol)
    start, _, _, _ = solve_ik(
        chain, target, best.expand(K, D).clone(), tol=tol, max_iters=max_iters
    )
    return _null_space_descent(chain, target, start, how, best.expand(K, D), how.iterations, tol)


def _clear_sweep(chain, p, q, how: ClearanceIK, generator, max_iters, first_max_iters, tol):
    """`_sweep` with every point moved in the null space by `how` (position targets)."""
    qs, res = [], []
    for t in range(p.shape[1]):
        q_prev = q
        q, r, _, _ = solve_ik(
            chain, p[:, t], q, tol=tol, max_iters=first_max_iters if t == 0 else max_iters
        )
        if t == 0:
            q = _clear_start(chain, p[:, 0], q, how, generator, first_max_iters, tol)
        else:
            q = _null_space_descent(chain, p[:, t], q, how, q_prev, how.iterations, tol)
        qs.append(q)
        res.append(_error(chain, q, p[:, t], None, 0.0)[1])
    return torch.stack(qs, dim=1), torch.stack(res, dim=1)
