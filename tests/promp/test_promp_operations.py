"""Combining ProMPs (promp/operations.py) and their timing and via-point helpers
(`ProMP.time_scaled`, `phase_profile`, `condition_state`), against closed forms."""

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.errors import UserInputError
from torch_demoopt.promp import (
    GaussianBasis,
    ProMP,
    SequenceBasis,
    VonMisesBasis,
    blend,
    coactivate,
    linear_phase,
    sequence,
    smoothstep,
    superpose,
)

F64 = torch.float64
D, J = 2, 12


def _promp(seed: int, J: int = J, duration: float = 1.0, basis=None) -> ProMP:  # noqa: N803
    g = torch.Generator().manual_seed(seed)
    basis = basis or GaussianBasis(J)
    M = D * basis.n_basis  # noqa: N806
    a = torch.randn(M, M, generator=g, dtype=F64)
    cov = a @ a.T / M + 0.05 * torch.eye(M, dtype=F64)
    return ProMP(basis, torch.randn(M, generator=g, dtype=F64), cov, 1e-6, D, duration=duration)


def _weights_of(promp: ProMP, centres_below: float) -> torch.Tensor:
    """Indices of the weights whose basis centre lies below a phase (DoF-major)."""
    early = torch.nonzero(promp.basis.centres < centres_below)[:, 0]
    return torch.cat([early + d * promp.n_basis for d in range(promp.n_dofs)])


# ------------------------------------------------------------------ co-activation


def test_constant_activations_give_the_product_of_gaussians():
    a, b = _promp(1), _promp(2)
    out = coactivate([a, b], [1.0, 0.5])
    la, lb = torch.linalg.inv(a.sigma_w), torch.linalg.inv(b.sigma_w)
    cov = torch.linalg.inv(la + 0.5 * lb)
    assert_close(out.sigma_w, cov, rtol=1e-9, atol=1e-12)
    assert_close(out.mu_w, cov @ (la @ a.mu_w + 0.5 * lb @ b.mu_w), rtol=1e-9, atol=1e-12)
    assert out.basis == a.basis and out.duration == a.duration


def test_one_primitive_at_full_activation_is_itself_and_the_product_narrows():
    a = _promp(1)
    assert_close(coactivate([a]).sigma_w, a.sigma_w, rtol=1e-9, atol=1e-12)
    both = coactivate([a, a])  # p^2: the same mean, half the covariance
    assert_close(both.mu_w, a.mu_w, rtol=1e-9, atol=1e-12)
    assert_close(both.sigma_w, a.sigma_w / 2, rtol=1e-9, atol=1e-12)


def test_time_varying_activations_follow_one_primitive_where_only_it_is_active():
    """Before the switch the weights keep a's distribution exactly; where only b is active,
    the result is b given the weights before (its conditional), so a goal b is pinned to
    is reached."""
    a, b = _promp(1, J=30), _promp(2, J=30)
    goal = torch.tensor([3.0, -2.0], dtype=F64)
    b = b.condition(1.0, goal, sigma_obs=1e-6)
    out = blend(a, b, at=0.5, width=0.2)
    early = _weights_of(a, 0.4)
    # exact up to round-off (b is nearly singular at its end: conditioned on the goal)
    assert_close(out.mu_w[early], a.mu_w[early], rtol=0, atol=1e-8)
    assert_close(out.sigma_w[early][:, early], a.sigma_w[early][:, early], rtol=0, atol=1e-8)
    end, _ = out.marginals(torch.tensor([1.0], dtype=F64))
    assert_close(end[0], goal, rtol=0, atol=1e-3)
    # past the switch each centre's weights given all weights before are b's conditional
    c = b.basis.centres
    for j in torch.nonzero(c > 0.6)[:, 0].tolist()[:3]:
        now, before = _weights_at(b, j), _weights_of(b, float(c[j]) - 1e-12)
        ref = _conditional(b, now, before)
        got = _conditional(out, now, before)
        assert_close(got[0], ref[0], rtol=0, atol=1e-6)
        assert_close(got[1], ref[1], rtol=1e-6, atol=1e-12)


def _weights_at(promp: ProMP, j: int) -> torch.Tensor:
    return torch.tensor([j + d * promp.n_basis for d in range(promp.n_dofs)])


def _conditional(promp: ProMP, now: torch.Tensor, before: torch.Tensor):
    """Regression matrix and covariance of the weights `now` given the weights `before`."""
    S = promp.sigma_w  # noqa: N806
    gain = S[now][:, before] @ torch.linalg.inv(S[before][:, before])
    return gain, S[now][:, now] - gain @ S[before][:, now]


def test_the_blend_of_two_identical_primitives_is_the_primitive():
    a = _promp(3)
    out = blend(a, a, at=0.4, width=0.3)
    assert_close(out.mu_w, a.mu_w, rtol=0, atol=1e-10)
    assert_close(out.sigma_w, a.sigma_w, rtol=0, atol=1e-10)


def test_activations_summing_to_one_over_copies_return_the_copy():
    a = _promp(4)
    out = coactivate(
        [a, a, a], [lambda z: 0.2 + 0 * z, lambda z: 0.3 + 0.5 * z, lambda z: 0.5 - 0.5 * z]
    )
    assert_close(out.sigma_w, a.sigma_w, rtol=0, atol=1e-10)
    assert_close(out.mu_w, a.mu_w, rtol=0, atol=1e-10)


def test_primitives_on_other_bases_are_projected_first():
    a, b = _promp(1), _promp(2, J=8)
    out = coactivate([a, b])
    assert out.basis == a.basis and out.n_basis == J
    z = linear_phase(50, dtype=F64)
    mean, _ = out.trajectory_distribution(z)
    assert bool(torch.isfinite(mean).all())


def test_the_smoothstep_is_exactly_off_then_on_and_flat_at_both_ends():
    z = linear_phase(101, dtype=F64)
    s = smoothstep(z, 0.5, 0.2)
    assert float(s[z < 0.4].abs().max()) == 0.0 and float((s[z > 0.6] - 1).abs().max()) == 0.0
    assert bool((s.diff() >= 0).all()) and abs(float(s[50]) - 0.5) < 1e-12


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda a, b: coactivate([a, b], [1.0, 1.5]), "outside \\[0, 1\\]"),
        (lambda a, b: coactivate([a, b], [1.0, lambda z: z - 0.5]), "outside \\[0, 1\\]"),
        (lambda a, b: coactivate([a, b], [0.0, 0.0]), "no primitive is active"),
        (lambda a, b: coactivate([a, b], [1.0]), "one activation per primitive"),
        (lambda a, b: coactivate([a, _promp(5, basis=VonMisesBasis(J))]), "mismatched bases"),
        (lambda a, b: coactivate([a, b.time_scaled(2.0)]), "different durations"),
        (lambda a, b: coactivate(a), "list of ProMPs"),
        (lambda a, b: blend(a, b, at=1.5), "would not start or not finish"),
        (lambda a, b: blend(a, b, at=0.95, width=0.2), "would not start or not finish"),
        (lambda a, b: blend(a, b, width=0.0), "width=0 must be > 0"),
        (lambda a, b: coactivate(iter([])), "non-empty list"),
        (lambda a, b: sequence(a, b, fade=0.05), "shorter than two of b's basis spacings"),
        (lambda a, b: superpose([a], b, [2.0]), "weight 0 has values"),
        (lambda a, b: sequence(a, _promp(5, basis=VonMisesBasis(J))), "rhythmic"),
        (lambda a, b: a.time_scaled(-1.0), "factor must be finite and > 0"),
        (lambda a, b: ProMP(a.basis, a.mu_w, a.sigma_w, 1e-6, D, duration=-2.0), "duration"),
    ],
)
def test_bad_arguments_give_one_line_errors(call, message):
    with pytest.raises(UserInputError, match=message) as err:
        call(_promp(1), _promp(2))
    assert "\n" not in str(err.value)


def test_a_different_number_of_dofs_is_refused():
    one = ProMP(GaussianBasis(J), torch.zeros(J, dtype=F64), torch.eye(J, dtype=F64), 1e-6, 1)
    with pytest.raises(UserInputError, match="different numbers of DoFs"):
        coactivate([_promp(1), one])


# ----------------------------------------------------------------------- sequencing


def test_a_sequence_keeps_the_first_and_joins_position_and_velocity():
    a, b = _promp(1, duration=2.0), _promp(2, J=9, duration=1.0)
    seq = sequence(a, b)
    assert isinstance(seq.basis, SequenceBasis) and seq.duration == 3.0
    assert abs(seq.basis.split - 2.0 / 3.0) < 1e-15
    # the first part is a, unchanged, over the first two thirds of the phase
    z = torch.linspace(0.0, 0.6, 31, dtype=F64)
    m_seq, c_seq = seq.trajectory_distribution(z, dz_dt=seq.phase_speed)
    m_a, c_a = a.trajectory_distribution(z / (2.0 / 3.0), dz_dt=a.phase_speed)
    assert_close(m_seq, m_a, rtol=0, atol=1e-12)
    assert_close(c_seq, c_a, rtol=0, atol=1e-12)
    # every sample's state at the end of a equals its state at the start of b
    w = seq.sample_weights(200, torch.Generator().manual_seed(0)).reshape(200, D, -1)
    ends = a.basis_matrix(torch.ones(1, dtype=F64), dz_dt=a.phase_speed)
    starts = b.basis_matrix(torch.zeros(1, dtype=F64), dz_dt=b.phase_speed)
    left = w[:, :, :J].reshape(200, -1) @ ends.T  # (n, 2D): position, velocity [unit/s]
    right = w[:, :, J:].reshape(200, -1) @ starts.T
    scale = float(left.abs().max())
    assert float((left - right).abs().max()) <= 1e-4 * scale
    mean_gap = seq.mu_w.reshape(D, -1)
    gap = ends @ mean_gap[:, :J].reshape(-1) - starts @ mean_gap[:, J:].reshape(-1)
    assert float(gap.abs().max()) <= 1e-6 * scale


def test_a_sequence_saves_and_loads(tmp_path):
    seq = sequence(_promp(1), _promp(2))
    seq.save(tmp_path / "seq.pt")
    back = ProMP.load(tmp_path / "seq.pt")
    assert back.basis == seq.basis and back.duration == seq.duration
    assert_close(back.sigma_w, seq.sigma_w, rtol=0, atol=0)


# -------------------------------------------------------------------- time, via points


def test_scaling_by_one_is_the_identity_and_by_two_the_same_path_at_half_speed():
    a = _promp(1)
    same = a.time_scaled(1.0)
    assert same.duration == a.duration
    assert_close(same.sigma_w, a.sigma_w, rtol=0, atol=0)
    slow = a.time_scaled(2.0)
    T = 51  # noqa: N806
    t_slow = torch.linspace(0.0, slow.duration, 2 * T - 1, dtype=F64)  # same time step
    m_slow, _ = slow.trajectory_distribution(t_slow / slow.duration, dz_dt=slow.phase_speed)
    m_a, _ = a.trajectory_distribution(linear_phase(T, dtype=F64), dz_dt=a.phase_speed)
    assert_close(m_slow[::2, :D], m_a[:, :D], rtol=0, atol=1e-9)  # the path, resampled
    assert_close(m_slow[::2, D:], m_a[:, D:] / 2, rtol=0, atol=1e-9)  # velocities halved


def test_a_phase_profile_integrates_the_speed_and_ends_at_one():
    a = _promp(1, duration=2.0)
    t, z, dz_dt = a.phase_profile([1.0, 1.0, 0.5], dt=0.25)
    assert_close(z[:4], torch.tensor([0.0, 0.125, 0.25, 0.3125], dtype=F64))
    assert float(z[-1]) == 1.0 and bool((z.diff() > 0).all())
    assert_close(dz_dt[:3], torch.tensor([0.5, 0.5, 0.25], dtype=F64))
    assert t.shape == z.shape == dz_dt.shape
    assert_close(t[:4], torch.tensor([0.0, 0.25, 0.5, 0.75], dtype=F64))
    # 0.25 of the phase in the first 0.5 s, then 0.75 at half speed, 0.25 / s: 3.5 s in all
    assert abs(float(t[-1]) - (0.5 + 0.75 / 0.25)) < 1e-12
    with pytest.raises(UserInputError, match="speed"):
        a.phase_profile([1.0, 0.0], dt=0.1)


def test_several_via_points_with_velocities_in_one_call():
    a = _promp(1, duration=2.0)
    z = torch.tensor([0.25, 0.75], dtype=F64)
    pos = torch.tensor([[0.5, -0.5], [1.0, 2.0]], dtype=F64)
    vel = torch.tensor([[0.1, 0.0], [-0.3, 0.2]], dtype=F64)
    out = a.condition_state(z, position=pos, velocity=vel, sigma_obs=1e-10)
    mean, _ = out.trajectory_distribution(z, dz_dt=out.phase_speed)
    assert_close(mean[:, :D], pos, rtol=0, atol=1e-5)
    assert_close(mean[:, D:], vel, rtol=0, atol=1e-5)
    # positions only: the same update as condition()
    only = a.condition_state(z, position=pos, sigma_obs=1e-6)
    ref = a.condition(z, pos, sigma_obs=1e-6)
    assert_close(only.mu_w, ref.mu_w, rtol=0, atol=1e-9)
    assert out.duration == a.duration
    # noise per via point: a loose second point moves the mean less toward it
    loose = a.condition_state(z, position=pos, sigma_obs=torch.tensor([1e-10, 1e2], dtype=F64))
    m_loose, _ = loose.marginals(z[1:])
    assert float((m_loose[0] - pos[1]).norm()) > 10 * float((mean[1, :D] - pos[1]).norm())


def test_condition_state_refuses_nothing_to_observe_and_bad_shapes():
    a = _promp(1)
    with pytest.raises(UserInputError, match="position, a velocity or both"):
        a.condition_state(0.5)
    with pytest.raises(UserInputError, match="velocity must have shape"):
        a.condition_state([0.2, 0.4], velocity=torch.zeros(3, D, dtype=F64))
    with pytest.raises(UserInputError, match="sigma_obs"):
        a.condition_state(0.5, position=torch.zeros(D, dtype=F64), sigma_obs=-1.0)


def _changed(d: ProMP, shift: torch.Tensor, scale: torch.Tensor) -> ProMP:
    """d with its weights shifted and its spread scaled per weight."""
    return ProMP(d.basis, d.mu_w + shift, scale[:, None] * d.sigma_w * scale[None, :], 1e-6, D)


def test_superposing_two_changes_of_one_prior_applies_both():
    """Two changes of d in different parts of the weights: superposed, both are kept (shifts
    added, scales multiplied), where the plain product averages each change away."""
    d = _promp(7)
    shift1, shift2 = torch.zeros(D * J, dtype=F64), torch.zeros(D * J, dtype=F64)
    shift1[:4], shift2[-4:] = 1.0, -2.0
    scale1, scale2 = torch.ones(D * J, dtype=F64), torch.ones(D * J, dtype=F64)
    scale1[:4], scale2[-5:] = 0.5, 0.8
    p1, p2 = _changed(d, shift1, scale1), _changed(d, shift2, scale2)
    both = superpose([p1, p2], d)
    assert_close(both.mu_w, d.mu_w + shift1 + shift2, rtol=0, atol=1e-12)
    s = scale1 * scale2
    assert_close(both.sigma_w, s[:, None] * d.sigma_w * s[None, :], rtol=1e-12, atol=1e-12)
    plain = coactivate([p1, p2])  # the product: each change pulled halfway back
    assert float((plain.mu_w - both.mu_w).abs().max()) > 0.3
    # one primitive: itself; weight 0.5: half its shift, the square root of its scale
    assert_close(superpose([p1], d).sigma_w, p1.sigma_w, rtol=1e-12, atol=1e-12)
    half = superpose([p1, p2], d, [0.5, 0.0])
    assert_close(half.mu_w, d.mu_w + shift1 / 2, rtol=0, atol=1e-12)
    h = scale1.sqrt()
    assert_close(half.sigma_w, h[:, None] * d.sigma_w * h[None, :], rtol=1e-12, atol=1e-12)


def test_superpose_refuses_bad_weights_and_a_missing_prior():
    d, p = _promp(7), _promp(1)
    with pytest.raises(UserInputError, match="outside \\[0, 1\\]"):
        superpose([p], d, [1.5])
    with pytest.raises(UserInputError, match="prior must be a ProMP"):
        superpose([p], None)
    with pytest.raises(UserInputError, match="one weight per primitive"):
        superpose([p, p], d, [1.0])


def test_a_sequence_with_a_fade_leaves_the_second_as_it_is_after_the_fade():
    """fade=0.3: every sample still joins in position and velocity, and past the fade (and
    the basis' reach) the second part is b itself, mean and spread."""
    a, b = _promp(1), _promp(2, J=30)
    seq = sequence(a, b, fade=0.3)
    w = seq.sample_weights(200, torch.Generator().manual_seed(0)).reshape(200, D, -1)
    ends = a.basis_matrix(torch.ones(1, dtype=F64), dz_dt=a.phase_speed)
    starts = b.basis_matrix(torch.zeros(1, dtype=F64), dz_dt=b.phase_speed)
    left = w[:, :, :J].reshape(200, -1) @ ends.T
    right = w[:, :, J:].reshape(200, -1) @ starts.T
    assert float((left - right).abs().max()) <= 1e-6 * float(left.abs().max())
    z = torch.linspace(0.5, 1.0, 26, dtype=F64)
    r = seq.basis.split
    m_seq, v_seq = seq.marginals(r + (1 - r) * z)
    m_b, v_b = b.marginals(z)
    # up to the ripple of the correction's projection onto b's basis
    gap = float((ends @ a.mu_w - starts @ b.mu_w).abs().max())
    assert_close(m_seq, m_b, rtol=0, atol=1e-4 * gap)
    assert_close(v_seq, v_b, rtol=1e-3, atol=1e-9)
    with pytest.raises(UserInputError, match="fade=1.5"):
        sequence(a, b, fade=1.5)


def test_a_primitive_without_spread_is_certainty_or_refused_never_nan():
    a = _promp(1)
    flat = ProMP(a.basis, a.mu_w + 1.0, torch.zeros_like(a.sigma_w), 1e-6, D)
    both = coactivate([a, flat])  # a certain primitive wins the product
    assert_close(both.mu_w, flat.mu_w, rtol=0, atol=1e-12)
    with pytest.raises(UserInputError, match="without any spread"):
        blend(a, flat)  # its conditionals are undefined


def test_float32_primitives_combine_as_accurately_as_float64():
    """The algebra runs in float64 (goal-pinned covariances are nearly singular); the
    result comes back in the caller's dtype."""
    goal = torch.tensor([3.0, -2.0], dtype=F64)
    a = _promp(1, J=30).condition(1.0, goal, sigma_obs=1e-6)
    b = _promp(2, J=30).condition(1.0, -goal, sigma_obs=1e-6)
    a32, b32 = a.to(dtype=torch.float32), b.to(dtype=torch.float32)
    # the same inputs in float64: what float32 rounding of the inputs leaves
    a64, b64 = a32.to(dtype=F64), b32.to(dtype=F64)
    for op in (lambda x, y: blend(x, y), lambda x, y: coactivate([x, y]), sequence):
        out = op(a32, b32)
        assert out.dtype == torch.float32
        assert_close(out.mu_w.double(), op(a64, b64).mu_w, rtol=0, atol=1e-5)


def test_projecting_onto_another_basis_does_not_count_the_noise_twice():
    from torch_demoopt.promp import on_basis

    a = _promp(1)
    a = ProMP(a.basis, a.mu_w, a.sigma_w, 0.1, D)  # a large sigma_y
    near = GaussianBasis(J, width=a.basis.width * 1.001)
    z = linear_phase(60, dtype=F64)
    _, var = a.marginals(z)
    _, var_on = on_basis(a, near).marginals(z)
    assert float((var_on / var - 1).abs().max()) < 0.02  # was up to 16 % with the noise twice


def test_condition_state_observes_only_the_dofs_asked_for():
    a = _promp(1)
    z = torch.tensor([0.4], dtype=F64)
    out = a.condition_state(z, velocity=torch.tensor([[0.7]], dtype=F64), dofs=[1], sigma_obs=1e-10)
    mean, _ = out.trajectory_distribution(z, dz_dt=out.phase_speed)
    assert abs(float(mean[0, D + 1]) - 0.7) < 1e-5  # DoF 1's velocity is pinned
    # the same as conditioning with the full stacked rows of DoF 1 only
    ref = a.condition_state(
        z, position=None, velocity=torch.tensor([[0.7]], dtype=F64), dofs=1, sigma_obs=1e-10
    )
    assert_close(out.mu_w, ref.mu_w, rtol=0, atol=1e-12)
    with pytest.raises(UserInputError, match="dofs=\\[1\\]"):
        a.condition_state(z, position=torch.zeros(1, D, dtype=F64), dofs=[1])
