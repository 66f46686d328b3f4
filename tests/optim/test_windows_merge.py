"""Sliding windows and the three merges (seed section 3.1.2, eq. 3.25)."""

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.coupling import active_segments, encounters
from torch_demoopt.optim.merge import average_merge, blend_merge, chain_merge, merge_windows
from torch_demoopt.optim.windows import Windows, parse_window_size

DT = torch.float64


@pytest.mark.parametrize(
    "size,T,expected",
    [
        (11, 41, 11),
        ("11", 41, 11),
        ("3/15", 15, 3),
        ("11/41", 41, 11),
        (0.2, 15, 3),
        ("41", 41, 41),
    ],
)
def test_parse_window_size(size, T, expected):
    assert parse_window_size(size, T) == expected


@pytest.mark.parametrize("size", [1, 42, "0/5", "abc", "1/0", True, 3.5, "3.5"])
def test_bad_window_sizes_raise(size):
    with pytest.raises(UserInputError):
        parse_window_size(size, 41)


def test_window_layout_covers_every_step():
    w = Windows.build(10, 4, stride=3)
    assert w.starts.tolist() == [0, 3, 6]
    assert w.coverage().min() >= 1
    seen = w.seen_before()
    assert seen[0].sum() == 0 and seen[1].tolist() == [True, False, False, False]
    with pytest.raises(UserInputError):
        Windows.build(10, 4, stride=5)
    single = Windows.build(10, 10)
    assert single.W == 1


def markov_gaussian(T=10, D=2, order=3, seed=0):
    """A Gaussian whose precision is banded (Markov of the given order in time)."""
    g = torch.Generator().manual_seed(seed)
    m = T * D
    band = torch.zeros(m, m, dtype=DT)
    for i in range(m):
        for j in range(m):
            if abs(i // D - j // D) <= order:
                band[i, j] = 1.0
    a = torch.randn(m, m, generator=g, dtype=DT) * band
    prec = a @ a.T * band + m * torch.eye(m, dtype=DT)
    return TrajectoryGaussian(torch.randn(T, D, generator=g, dtype=DT), torch.linalg.inv(prec))


def test_chain_merge_reproduces_a_markov_gaussian_from_its_windows():
    p = markov_gaussian(order=3)
    w = Windows.build(p.T, 4)  # window of order + 1 steps
    pw = p.windows(w.starts, 4)
    merged, info = chain_merge(pw.flat_mean, pw.covariance, w, p.D)
    assert_close(merged.mean, p.mean, rtol=1e-9, atol=1e-9)
    assert_close(merged.covariance, p.covariance, rtol=1e-8, atol=1e-9)


def test_chain_merge_keeps_window_marginals_of_any_gaussian():
    g = torch.Generator().manual_seed(1)
    m = 16
    a = torch.randn(m, m, generator=g, dtype=DT)
    p = TrajectoryGaussian(
        torch.randn(8, 2, generator=g, dtype=DT), a @ a.T + torch.eye(m, dtype=DT)
    )
    w = Windows.build(8, 3)
    pw = p.windows(w.starts, 3)
    merged, _ = chain_merge(pw.flat_mean, pw.covariance, w, 2)
    mw = merged.windows(w.starts, 3)
    assert_close(mw.flat_mean, pw.flat_mean, rtol=1e-9, atol=1e-9)
    assert_close(mw.covariance, pw.covariance, rtol=1e-8, atol=1e-9)


def test_chain_merge_is_positive_definite_for_inconsistent_windows():
    g = torch.Generator().manual_seed(2)
    w = Windows.build(9, 4)
    m = 4 * 2
    a = torch.randn(w.W, m, m, generator=g, dtype=DT)
    cov = a @ a.mT + 0.1 * torch.eye(m, dtype=DT)
    mean = 10 * torch.randn(w.W, m, generator=g, dtype=DT)
    merged, _ = chain_merge(mean, cov, w, 2)
    assert torch.linalg.eigvalsh(merged.covariance).min() > 0


def test_average_merge_reproduces_a_banded_gaussian_and_repairs_others():
    # covariance banded within the window length: eq. 3.25 reproduces it exactly
    T, D, S = 8, 1, 3
    idx = torch.arange(T)
    cov = torch.where((idx[:, None] - idx[None]).abs() < S, 0.3, 0.0).to(DT) + torch.eye(
        T, dtype=DT
    )
    p = TrajectoryGaussian(torch.randn(T, D, dtype=DT), cov)
    w = Windows.build(T, S)
    pw = p.windows(w.starts, S)
    merged, info = average_merge(pw.flat_mean, pw.covariance, w, D)
    assert not info.repaired
    assert_close(merged.mean, p.mean)
    assert_close(merged.covariance, p.covariance)
    # strongly disagreeing windows: not PD any more, repaired and flagged
    bad_cov = pw.covariance.clone()
    bad_cov[::2] = torch.eye(S, dtype=DT) * 1e-3 + 0.999
    fixed, info = average_merge(pw.flat_mean, bad_cov, w, D)
    assert info.repaired
    assert torch.linalg.eigvalsh(fixed.covariance).min() > 0


def test_blend_merge_reproduces_a_smooth_gaussian_statistically():
    p = markov_gaussian(T=8, D=1, order=2, seed=3)
    w = Windows.build(8, 4)
    pw = p.windows(w.starts, 4)
    merged, info = blend_merge(
        pw.flat_mean,
        pw.covariance,
        w,
        1,
        samples=1500,
        generator=torch.Generator().manual_seed(0),
        mismatch=1e9,
    )
    assert info.kept_fraction == 1.0
    sd = p.variance.sqrt().reshape(-1)
    assert_close(merged.mean.reshape(-1), p.mean.reshape(-1), atol=float(0.1 * sd.max()), rtol=0)
    # blending averages matched neighbours: variances stay within a factor of the truth
    ratio = merged.variance.reshape(-1) / p.variance.reshape(-1)
    assert torch.all(ratio > 0.4) and torch.all(ratio < 1.5)


def test_blend_of_two_fixed_windows_is_the_linear_ramp_over_their_overlap():
    # near-deterministic windows at 0 and at 1, overlapping on steps 2-3: the blend weights
    # the second piece by 1/3 and 2/3 across the overlap (the pseudo code's linear ramp)
    w = Windows.build(6, 4, stride=2)
    mean = torch.stack([torch.zeros(4, dtype=DT), torch.ones(4, dtype=DT)])
    cov = 1e-10 * torch.eye(4, dtype=DT).expand(2, 4, 4)
    merged, _ = blend_merge(mean, cov, w, 1, samples=50, generator=torch.Generator().manual_seed(0))
    want = torch.tensor([0, 0, 1 / 3, 2 / 3, 1, 1], dtype=DT)
    assert_close(merged.mean[:, 0], want, rtol=0, atol=1e-4)


def test_blend_drops_matches_beyond_the_mismatch_bound():
    w = Windows.build(6, 4, stride=2)
    mean = torch.zeros(2, 4, dtype=DT)
    cov = torch.eye(4, dtype=DT).expand(2, 4, 4)
    kept = []
    for mismatch in (1.5, 1e9):
        g = torch.Generator().manual_seed(0)
        _, info = blend_merge(mean, cov, w, 1, samples=400, generator=g, mismatch=mismatch)
        kept.append(info.kept_fraction)
    assert kept[0] < 1.0 and kept[1] == 1.0


@pytest.mark.parametrize("T,S,stride", [(10, 4, 1), (10, 4, 3), (11, 4, 3), (9, 9, 1)])
def test_window_gather_and_sums_equal_explicit_slices(T, S, stride):  # noqa: N803
    w = Windows.build(T, S, stride)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(5, T, 2, generator=g, dtype=DT)
    r = torch.randn(5, T, generator=g, dtype=DT)
    xs, sums = w.gather(x), w.sum_over_windows(r)
    assert xs.shape == (w.W, 5, S, 2) and sums.shape == (w.W, 5)
    for i, s in enumerate(w.starts.tolist()):
        assert s + S <= T
        assert torch.equal(xs[i], x[:, s : s + S])
        assert_close(sums[i], r[:, s : s + S].sum(-1), rtol=1e-12, atol=1e-12)
    assert int(w.starts[-1]) == T - S  # the last window ends at the last step


def test_merge_dispatch_rejects_unknown_kind():
    w = Windows.build(4, 2)
    with pytest.raises(UserInputError):
        merge_windows(
            "bogus", torch.zeros(3, 2, dtype=DT), torch.eye(2, dtype=DT).expand(3, 2, 2), w, 1
        )


def test_segments_and_encounters():
    a = torch.tensor([0, 1, 1, 0, 0, 1, 0, 0, 0, 0, 1, 1], dtype=torch.bool)
    assert active_segments(a) == [(1, 3), (5, 6), (10, 12)]
    assert encounters(a, window_size=4) == [(1, 6), (10, 12)]
    assert encounters(torch.zeros(5, dtype=torch.bool), 3) == []
