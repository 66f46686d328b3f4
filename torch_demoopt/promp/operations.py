"""Combining ProMPs: co-activation, blending, sequencing and superposing (seed section
2.5.2 and its Fig. 2.4, after Paraschos et al., "Probabilistic Movement Primitives", NIPS
2013). The choices and what was measured: docs/design-notes.md, "Combining primitives".

**Co-activation** (`coactivate`) is the product of K primitives with activations
alpha_i in [0, 1]: p*(w) ∝ prod_i p_i(w)^alpha_i. For constant activations this is a
Gaussian with precision sum_i alpha_i Sigma_i^-1 and mean
Sigma* sum_i alpha_i Sigma_i^-1 mu_i, exact when the primitives share their basis (primitives
on different bases are first projected onto the first one's through their trajectory
distributions, eq. 2.15, then `ProMP.from_gaussian`).

**Time-varying activations** alpha_i(z): a causal product. Each primitive's density factors
by the chain rule over its weights in the order of their basis centres c_1 < ... < c_J,
p_i(w) = prod_j p_i(w_j | w_<j) (w_j: the D weights of centre j). Centre by centre, the next
weights are drawn from q_j(w_j | w_<j) ∝ prod_i p_i(w_j | w_<j)^alpha_i(c_j), normalised:
the activation-weighted product of what each primitive does next given the motion so far.
With G_i = L_i^-1 (Sigma_i = L_i L_i^T in centre order, block lower triangular) that is the
linear system Q w = h + e, e_j ~ N(0, Q_jj), Q = sum_i A_i G_i,jj^T G_i and
h = sum_i A_i G_i,jj^T G_i mu_i (A_i: the activations per weight). Hence copies of p whose
activations sum to 1 give p; the weights before a switch keep the first primitive's
distribution exactly (each later factor integrates to 1); where only primitive i is active
the result is p_i given the motion so far. (Paraschos et al. multiply the per-step
marginals, which drops the correlation across time that keeps samples smooth.) Constant
activations take the product above, not this path: with constant activations the two
differ (the normalisers depend on the history).

**Blending** (`blend`) switches from primitive a to b around phase ``at``: alpha_b(z) = s(z)
and alpha_a = 1 - s, with s the quintic smoothstep rising over
[at - width / 2, at + width / 2] (a sigmoid that is exactly 0 before and 1 after, so the
blend is a exactly before the switch and b given the motion so far after it).

**Superposition** (`superpose`) is for primitives that are each a change of the same
prior d (optimised from the same demonstrations around different obstacles), where their
product would count d twice and average each detour with the other's undisturbed path.
Each primitive is read as the optimiser makes it (optim/deformation.py): a mean shift
delta_i = mu_i - mu_d and a per-weight scale s_i = sqrt(diag Sigma_i / diag Sigma_d) of d's
spread; the result is

    mu* = mu_d + sum_i alpha_i delta_i,   Sigma* = S* Sigma_d S*,  S* = diag(prod_i s_i^alpha_i),

exact for primitives whose weights are of that form, d's correlations kept, positive
definite by construction. The ProMP of an optimised distribution is of that form in
trajectory space and nearly so in its weights (the projection onto overlapping basis
functions mixes neighbouring scales).

**Sequencing** (`sequence`) runs b after a: the joined primitive lives on a `SequenceBasis`
(a's basis over the first a.duration / (a.duration + b.duration) of the phase, b's over the
rest). a keeps its distribution; b is conditioned on a's end state, position and velocity,
as a random observation (eqs. 2.16-2.19 with w_a in the observation), so every sample of
the sequence, not only the mean, continues without a jump in position or velocity.

Time scaling and via points with velocities are `ProMP.time_scaled`, `ProMP.phase_profile`
and `ProMP.condition_state` (promp/promp.py). Shapes: weights are DoF-major (``d * J + j``)
as everywhere in the package.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError
from torch_demoopt.promp.basis import SequenceBasis, VonMisesBasis, linear_phase
from torch_demoopt.promp.promp import ProMP, _sym

__all__ = [
    "blend",
    "check_switch",
    "coactivate",
    "on_basis",
    "sequence",
    "smoothstep",
    "superpose",
]

Activation = float | Callable[[Tensor], Tensor]

# relative size of the observation noise that joins a sequence (of the observed state's
# prior variance): small enough for a joint continuous to 1e-6, large enough to factor
_JOIN_NOISE = 1e-12


def check_switch(at: float, width: float, where: str) -> None:
    """A switch over [at - width / 2, at + width / 2] that lies inside [0, 1].

    Raises:
        UserInputError: it does not (it would not start or not finish), or width <= 0.
    """
    if not width > 0.0:
        raise UserInputError(f"{where}: width={width:g} must be > 0 (a span of phase).")
    start, end = at - width / 2, at + width / 2
    if start < -1e-12 or end > 1.0 + 1e-12:
        raise UserInputError(
            f"{where}: a switch at={at:g} over width={width:g} runs from phase {start:g} to "
            f"{end:g}, outside [0, 1], so it would not start or not finish; keep "
            "width / 2 <= at <= 1 - width / 2."
        )


def smoothstep(z: Tensor, at: float, width: float) -> Tensor:
    """Quintic smoothstep over phase: 0 before ``at - width / 2``, 1 after ``at + width / 2``,
    ``10 u^3 - 15 u^4 + 6 u^5`` in between (flat to second order at both ends) [-]."""
    u = ((z - at) / width + 0.5).clamp(0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def _check_compatible(promps: Sequence[ProMP], where: str) -> tuple[list[ProMP], torch.dtype]:
    """The primitives as a list, checked to combine, in float64 on the first one's device
    (the algebra of nearly singular, goal-pinned covariances needs it), and the first one's
    dtype (the result's)."""
    if isinstance(promps, ProMP):
        raise UserInputError(f"{where}: pass a non-empty list of ProMPs.")
    try:
        promps = list(promps)
    except TypeError:
        raise UserInputError(f"{where}: pass a non-empty list of ProMPs.") from None
    if not promps:
        raise UserInputError(f"{where}: pass a non-empty list of ProMPs.")
    bad = [type(p).__name__ for p in promps if not isinstance(p, ProMP)]
    if bad:
        raise UserInputError(f"{where}: every primitive must be a ProMP, got {bad}.")
    first = promps[0]
    dofs = [p.n_dofs for p in promps]
    if len(set(dofs)) != 1:
        raise UserInputError(
            f"{where}: the primitives have different numbers of DoFs {dofs}; combine "
            "primitives of the same space (all task space or all joint space)."
        )
    rhythmic = [isinstance(p.basis, VonMisesBasis) for p in promps]
    if any(rhythmic) and not all(rhythmic):
        raise UserInputError(
            f"{where}: mismatched bases: rhythmic (von Mises) and stroke bases cannot be "
            "combined; their phases mean different things."
        )
    durations = [p.duration for p in promps]
    if max(durations) - min(durations) > 1e-9 * max(durations):
        raise UserInputError(
            f"{where}: the primitives run for different durations {durations} s; combine "
            "them at a common speed (ProMP.time_scaled) first."
        )
    return [p.to(device=first.device, dtype=torch.float64) for p in promps], first.dtype


def on_basis(promp: ProMP, basis) -> ProMP:
    """``promp`` on another basis of the same kind: itself if the bases are equal, else the
    projection of its noise-free trajectory distribution Psi Sigma_w Psi^T (eq. 2.15
    without sigma_y, which it keeps as its own) at max(100, 4 J) phases
    (`ProMP.from_gaussian`, a relative regulariser of 1e-12 only)."""
    if promp.basis == basis:
        return promp
    T = max(100, 4 * max(promp.n_basis, basis.n_basis))  # noqa: N806
    z = linear_phase(T, dtype=promp.dtype, device=promp.device)
    mean, cov = promp.trajectory_distribution(z)
    cov = cov - torch.diag(promp.sigma_y.repeat(T))
    out = ProMP.from_gaussian(mean, cov, basis, z=z, sigma_y=promp.sigma_y, sigma_w_reg=1e-12)
    return out.time_scaled(promp.duration)


def _one_each(values, n: int, what: str, where: str) -> list:
    """`values` as a list of one per primitive (None: all 1)."""
    if values is None:
        return [1.0] * n
    if isinstance(values, (str, bytes)) or len(values) != n:
        raise UserInputError(f"{where}: give one {what} per primitive ({n}), got {values!r}.")
    return list(values)


def _activation_values(
    a: Activation, z: Tensor, index: int, where: str, what: str = "activation"
) -> Tensor:
    if callable(a):
        try:
            v = torch.as_tensor(a(z), dtype=z.dtype, device=z.device)
        except Exception as err:  # a user's callable may fail in any way
            raise UserInputError(
                f"{where}: {what} {index} failed on the phases ({type(err).__name__}: "
                f"{err}); pass a float or a function of a (J,) phase tensor."
            ) from None
        v = v.expand(z.shape) if v.ndim == 0 else v
        if v.shape != z.shape:
            raise UserInputError(
                f"{where}: {what} {index} returned shape {tuple(v.shape)} for phases of "
                f"shape {tuple(z.shape)}; return one value per phase."
            )
    else:
        try:
            v = torch.full_like(z, float(a))
        except (TypeError, ValueError):
            raise UserInputError(
                f"{where}: {what} {index} must be a float or a function of the phase, got {a!r}."
            ) from None
    if not bool(torch.isfinite(v).all()) or bool(((v < 0) | (v > 1)).any()):
        bad = v[~torch.isfinite(v) | (v < 0) | (v > 1)][:3].tolist()
        raise UserInputError(
            f"{where}: {what} {index} has values {bad} outside [0, 1]; activations "
            "weigh each primitive between off (0) and fully on (1)."
        )
    return v


def coactivate(promps: Sequence[ProMP], activations: Sequence[Activation] | None = None) -> ProMP:
    """The product of primitives with constant or time-varying activations (module
    docstring); returns a ProMP on the first primitive's basis.

    Args:
        promps: K >= 1 ProMPs with the same DoFs, kind of basis and duration.
        activations: one per primitive, a float in [0, 1] or a function of the phase
            ((J,) tensor of the basis centres' phases, clipped to [0, 1] -> (J,) values in
            [0, 1]); None: all 1 (the plain product of experts). All floats: the product;
            any function among them: the causal product for all (module docstring), which
            differs from the product even for constant functions.
    Raises:
        UserInputError: mismatched primitives, activations outside [0, 1], or a phase where
            no primitive is active.
    """
    where = "coactivate"
    promps, dtype = _check_compatible(promps, where)
    activations = _one_each(activations, len(promps), "activation", where)
    basis = promps[0].basis
    promps = [on_basis(p, basis) for p in promps]
    D = promps[0].n_dofs  # noqa: N806
    centres = basis.centres.to(dtype=promps[0].dtype, device=promps[0].device)
    z = centres.clamp(0.0, 1.0)
    order = torch.argsort(centres, stable=True)
    values = [_activation_values(a, z, i, where) for i, a in enumerate(activations)]
    total = torch.stack(values).sum(0)
    if bool((total <= 0).any()):
        off = z[total <= 0][:3].tolist()
        raise UserInputError(
            f"{where}: no primitive is active at phase(s) {off}; the activations must sum to "
            "more than 0 at every phase."
        )
    sigma_y = torch.stack([p.sigma_y for p in promps]).max(0).values
    if all(not callable(a) for a in activations):
        mu, sigma = _product(promps, [float(v[0]) for v in values])
    else:
        mu, sigma = _causal_product(promps, values, order, D)
    return ProMP._from_parts(basis, mu, sigma, sigma_y, D, promps[0].duration).to(dtype=dtype)


def superpose(
    promps: Sequence[ProMP], prior: ProMP, weights: Sequence[Activation] | None = None
) -> ProMP:
    """The changes each primitive makes to a shared ``prior``, applied together (module
    docstring): mean shifts added, per-weight scales of the prior's spread multiplied.

    Args:
        promps: K >= 1 ProMPs, each a change of ``prior`` (e.g. optimised from the same
            demonstrations around different obstacles), same DoFs, kind of basis, duration.
        prior: the ProMP they changed (the demos' ProMP, `promp_from_distribution` of d).
        weights: one per primitive, a float in [0, 1] or a function of the phase (as
            `coactivate`'s activations): how much of its change to apply; None: all 1.

    Returns:
        A ProMP on the prior's basis, with the prior's noise and duration.
    """
    where = "superpose"
    if not isinstance(prior, ProMP):
        raise UserInputError(f"{where}: prior must be a ProMP, got {type(prior).__name__}.")
    dtype = prior.dtype
    promps, _ = _check_compatible(promps, where)
    weights = _one_each(weights, len(promps), "weight", where)
    prior = _check_compatible([prior, *promps], where)[0][0]
    promps = [on_basis(p.to(device=prior.device), prior.basis) for p in promps]
    z = prior.basis.centres.to(dtype=prior.dtype, device=prior.device).clamp(0.0, 1.0)
    D = prior.n_dofs  # noqa: N806
    spread = torch.diagonal(prior.sigma_w).clamp_min(1e-300)
    mu, log_scale = prior.mu_w.clone(), torch.zeros_like(prior.mu_w)
    for i, (p, w) in enumerate(zip(promps, weights, strict=True)):
        alpha = _activation_values(w, z, i, where, "weight").repeat(D)  # DoF-major, per weight
        mu = mu + alpha * (p.mu_w - prior.mu_w)
        log_scale = (
            log_scale + alpha * 0.5 * (torch.diagonal(p.sigma_w).clamp_min(1e-300) / spread).log()
        )
    scale = log_scale.exp()
    sigma = _sym(scale[:, None] * prior.sigma_w * scale[None, :])
    return ProMP._from_parts(prior.basis, mu, sigma, prior.sigma_y, D, prior.duration).to(
        dtype=dtype
    )


def _product(promps: list[ProMP], alphas: list[float]) -> tuple[Tensor, Tensor]:
    """prod_i p_i(w)^alpha_i (module docstring), as a fold of two-Gaussian products in
    covariance form, N(m, S) N(mu_i, Sigma_i / alpha_i) -> K = S (S + Sigma_i / alpha_i)^-1,
    m + K (mu_i - m), (I - K) S: no single covariance is inverted, so goal-pinned, nearly
    singular ones stay accurate (their sum is far better conditioned)."""
    mean, cov = None, None
    for p, alpha in zip(promps, alphas, strict=True):
        if alpha <= 0:
            continue  # p^0 = 1
        S_i = p.sigma_w / alpha  # noqa: N806
        if mean is None:
            mean, cov = p.mu_w, S_i
            continue
        L = _factor(_sym(cov + S_i), "the sum of two weight covariances")
        gain = torch.cholesky_solve(cov, L).T  # S (S + S_i)^-1 (S, S_i symmetric)
        mean = mean + gain @ (p.mu_w - mean)
        cov = _sym(cov - gain @ cov)
    return mean, cov


def _causal_product(
    promps: list[ProMP],
    values: list[Tensor],
    order: Tensor,
    D: int,  # noqa: N803
) -> tuple[Tensor, Tensor]:
    """prod_j q_j(w_j | w_<j), q_j the normalised product of the primitives' conditionals
    raised to their activations at centre j (module docstring), as the linear system
    Q w = h + e, e_j ~ N(0, P_j): Q = sum_i A_i G_i,jj^T G_i (G_i = L_i^-1 in centre
    order, block lower triangular), h = sum_i A_i G_i,jj^T G_i mu_i, P_j = Q_jj."""
    M = promps[0].mu_w.shape[0]  # noqa: N806
    J = M // D  # noqa: N806
    like = promps[0].mu_w
    perm = (torch.arange(D, device=like.device)[None, :] * J + order[:, None]).reshape(-1)
    eye = torch.eye(M, dtype=like.dtype, device=like.device)
    Q = torch.zeros_like(eye)
    h = torch.zeros_like(like)
    for p, v in zip(promps, values, strict=True):
        G = torch.linalg.solve_triangular(_factor(p.sigma_w[perm][:, perm]), eye, upper=False)
        blocks = torch.diagonal(G.reshape(J, D, J, D), dim1=0, dim2=2).permute(2, 0, 1)
        a = v[order][:, None, None]  # (J, 1, 1): the activation of each centre
        left = torch.block_diag(*(a * blocks.transpose(1, 2)).unbind(0))  # A G_jj^T
        Q += left @ G
        h += left @ (G @ p.mu_w[perm])
    Qb = torch.diagonal(Q.reshape(J, D, J, D), dim1=0, dim2=2).permute(2, 0, 1)  # P_j
    P = torch.block_diag(*_sym(Qb).unbind(0))
    mean_c = torch.linalg.solve(Q, h)
    Qi = torch.linalg.solve(Q, eye)
    cov_c = _sym(Qi @ P @ Qi.T)
    inverse = torch.empty_like(perm)
    inverse[perm] = torch.arange(M, device=like.device)
    return mean_c[inverse], cov_c[inverse][:, inverse]


def _factor(S: Tensor, what: str = "a weight covariance") -> Tensor:
    """Cholesky factor, with a jitter of 1e-12 x the mean diagonal if S is singular."""
    L, info = torch.linalg.cholesky_ex(S)
    if int(info) == 0:
        return L
    scale = float(torch.diagonal(S).mean())
    if not scale > 0:
        raise UserInputError(
            f"combining ProMPs: {what} is zero (a primitive without any spread); give it a "
            "covariance, e.g. refit it with sigma_w_reg > 0."
        )
    eye = torch.eye(S.shape[0], dtype=S.dtype, device=S.device)
    for jitter in (1e-12, 1e-10, 1e-8):
        L, info = torch.linalg.cholesky_ex(S + jitter * scale * eye)
        if int(info) == 0:
            return L
    raise UserInputError(
        f"combining ProMPs: {what} is not positive definite; refit the primitive with a "
        "larger sigma_w_reg."
    )


def blend(a: ProMP, b: ProMP, at: float = 0.5, width: float = 0.2) -> ProMP:
    """From primitive ``a`` into ``b`` around phase ``at`` (module docstring): the
    co-activation with activations 1 - s and s, s the smoothstep over
    [at - width / 2, at + width / 2].

    Args:
        a, b: ProMPs with the same DoFs and duration (b is projected onto a's basis if
            their bases differ).
        at: phase of the switch's middle, in [0, 1] [-].
        width: phase over which the switch happens, > 0 [-].
    """
    where = "blend"
    try:
        at, width = float(at), float(width)
    except (TypeError, ValueError):
        raise UserInputError(
            f"{where}: at and width must be numbers, got {at!r}, {width!r}."
        ) from None
    check_switch(at, width, where)
    return coactivate(
        [a, b],
        [lambda z: 1.0 - smoothstep(z, at, width), lambda z: smoothstep(z, at, width)],
    )


def _end_rows(p: ProMP, phase: float) -> Tensor:
    """(2D, M) rows observing position and velocity [unit/s] at ``phase``."""
    z = torch.tensor([phase], dtype=p.dtype, device=p.device)
    return p.basis_matrix(z, dz_dt=p.phase_speed)


def _fade_weights(b: ProMP, fade: float) -> Tensor:
    """(Mb, 2D): weights of corrections c_k on b's basis, one per DoF and per position /
    velocity, that change b's start state by the unit vector e_k and vanish after ``fade``
    of b's phase: c(tau) = (1 - s(tau)) for a position, tau (1 - s(tau)) for a velocity
    [unit/s], tau the time into b and s the smoothstep over [0, fade * b.duration];
    projected onto b's basis (ridge operator) and made exact at the start."""
    from torch_demoopt.promp.promp import ridge_operator

    D, J = b.n_dofs, b.n_basis  # noqa: N806
    T = max(200, 4 * J)  # noqa: N806
    z = linear_phase(T, dtype=b.dtype, device=b.device)
    tau = z * b.duration
    horizon = fade * b.duration
    keep = 1.0 - smoothstep(tau, horizon / 2, horizon)  # 1 at the start, 0 from `horizon`
    A = ridge_operator(b.basis(z), 1e-9)  # (J, T)
    shapes = torch.stack([A @ keep, A @ (tau * keep)])  # (2, J): position, velocity
    F = b.mu_w.new_zeros(D * J, 2 * D)
    for d in range(D):
        F[d * J : (d + 1) * J, d] = shapes[0]
        F[d * J : (d + 1) * J, D + d] = shapes[1]
    Hb = _end_rows(b, 0.0)  # (2D, Mb)
    return F @ torch.linalg.inv(Hb @ F)  # exactly the unit changes at the start


def sequence(a: ProMP, b: ProMP, fade: float | None = None) -> ProMP:
    """``b`` after ``a`` (module docstring): one ProMP of duration a.duration + b.duration
    on a `SequenceBasis`, a unchanged, b starting at a's end position and velocity.

    Args:
        a, b: stroke ProMPs with the same DoFs (any bases and durations).
        fade: how b absorbs the difference between its start state and a's end state, per
            sample. None: b conditioned on a's end state (its own correlations carry the
            difference on, eqs. 2.16-2.19); a fraction of b's phase in (0, 1]: a smooth
            correction that matches position and velocity at the junction and fades out
            (quintic smoothstep) by then, b unchanged after it. Use a fade when a's end
            state varies far more than b's start does: conditioning then extrapolates b's
            correlations and widens b (measured: docs/design-notes.md).
    """
    where = "sequence"
    if fade is not None:
        try:
            fade = float(fade)
        except (TypeError, ValueError):
            raise UserInputError(f"{where}: fade must be None or a number, got {fade!r}.") from None
        if not 0.0 < fade <= 1.0:
            raise UserInputError(f"{where}: fade={fade} must be in (0, 1] (a fraction of b).")
        shortest = 2.0 / max(b.n_basis - 1, 1)
        if fade < shortest:
            raise UserInputError(
                f"{where}: fade={fade:g} is shorter than two of b's basis spacings "
                f"(2 / (J - 1) = {shortest:.3g} for J = {b.n_basis}): b's basis cannot fade "
                "a correction out that fast; use a longer fade or more basis functions."
            )
    for name, p in (("a", a), ("b", b)):
        if not isinstance(p, ProMP):
            raise UserInputError(f"{where}: {name} must be a ProMP, got {type(p).__name__}.")
        if isinstance(p.basis, VonMisesBasis):
            raise UserInputError(
                f"{where}: {name} is rhythmic (von Mises basis); only stroke primitives, "
                "which end, can be sequenced."
            )
    if a.n_dofs != b.n_dofs:
        raise UserInputError(
            f"{where}: a has {a.n_dofs} DoFs and b {b.n_dofs}; sequence primitives of one space."
        )
    dtype = a.dtype  # the algebra in float64 (goal-pinned covariances), the result in a's
    a, b = a.to(dtype=torch.float64), b.to(device=a.device, dtype=torch.float64)
    D, Ja, Jb = a.n_dofs, a.n_basis, b.n_basis  # noqa: N806
    Ha, Hb = _end_rows(a, 1.0), _end_rows(b, 0.0)  # (2D, Ma), (2D, Mb)
    Sa, Sb = a.sigma_w, b.sigma_w
    HSb = Hb @ Sb
    prior = _sym(HSb @ Hb.T)
    R = torch.diag(_JOIN_NOISE * torch.diagonal(prior).clamp_min(1e-300))
    if fade is None:  # b's weights given its start state
        Lc = _factor(_sym(prior + R), "the start state's covariance of b")
        K = torch.cholesky_solve(HSb, Lc).T  # (Mb, 2D)
    else:  # weights of a correction of the start state that fades out
        K = _fade_weights(b, fade)
        R = torch.zeros_like(R)
    eye = torch.eye(Sb.shape[0], dtype=a.dtype, device=a.device)
    IKH = eye - K @ Hb
    mu_b = IKH @ b.mu_w + K @ (Ha @ a.mu_w)
    S_bb = IKH @ Sb @ IKH.T + K @ (Ha @ Sa @ Ha.T + R) @ K.T
    S_ba = K @ Ha @ Sa  # cov(w_b, w_a)
    # DoF-major layout of the joined weights: DoF d holds [w_a (Ja), w_b (Jb)]
    J = Ja + Jb  # noqa: N806
    ia = (torch.arange(D)[:, None] * J + torch.arange(Ja)[None, :]).reshape(-1)
    ib = (torch.arange(D)[:, None] * J + Ja + torch.arange(Jb)[None, :]).reshape(-1)
    ia, ib = ia.to(a.device), ib.to(a.device)
    mu = a.mu_w.new_zeros(D * J)
    mu[ia], mu[ib] = a.mu_w, mu_b
    S = a.mu_w.new_zeros(D * J, D * J)
    S[ia[:, None], ia[None, :]] = Sa
    S[ib[:, None], ib[None, :]] = S_bb
    S[ib[:, None], ia[None, :]] = S_ba
    S[ia[:, None], ib[None, :]] = S_ba.T
    total = a.duration + b.duration
    basis = SequenceBasis(a.basis, b.basis, a.duration / total)
    sigma_y = torch.maximum(a.sigma_y, b.sigma_y)
    return ProMP._from_parts(basis, mu, _sym(S), sigma_y, D, total).to(dtype=dtype)
