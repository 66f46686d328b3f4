"""Seeded toy demonstration sets: determinism, closed forms, smooth vs rough halves."""

import math

import pytest
import torch

from torch_demoopt.demos import half_smooth_half_rough, smooth_1d
from torch_demoopt.errors import UserInputError


def _g(seed):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize(
    "make",
    [
        lambda g, **kw: smooth_1d(6, 30, g, **kw),
        lambda g, **kw: half_smooth_half_rough(6, 30, g, D=2, **kw),
    ],
)
def test_deterministic_for_a_seed_and_dtype_independent(make):
    a, b, c = make(_g(7)), make(_g(7)), make(_g(8))
    torch.testing.assert_close(a.positions, b.positions, rtol=0, atol=0)
    assert (a.positions - c.positions).abs().max() > 1e-3
    f = make(_g(7), dtype=torch.float32)
    assert f.positions.dtype == torch.float32
    torch.testing.assert_close(f.positions, a.positions.float(), rtol=0, atol=0)
    assert a.units == "a.u." and a.source.startswith("synthetic:")


def test_shapes_and_zero_amplitude_is_the_mean_curve():
    d = smooth_1d(4, 25, _g(0), amplitude=0.0)
    assert (d.K, d.T, d.D) == (4, 25, 1)
    s = torch.linspace(0, 1, 25, dtype=torch.float64)
    torch.testing.assert_close(
        d.positions, torch.sin(math.pi * s).expand(4, 25)[..., None], rtol=0, atol=1e-15
    )
    h = half_smooth_half_rough(3, 20, _g(0), D=3, amplitude=0.0, rough_std=0.0)
    assert (h.K, h.T, h.D) == (3, 20, 3)
    s20 = torch.linspace(0, 1, 20, dtype=torch.float64)
    expected = torch.sin(math.pi * s20)[None, :, None].expand(3, 20, 3)
    torch.testing.assert_close(h.positions, expected, rtol=0, atol=1e-15)


def _lag1_corr(x: torch.Tensor) -> torch.Tensor:
    """(T-1,) correlation across demos between steps t and t+1 of (K, T) data."""
    z = (x - x.mean(0)) / x.std(0)
    return (z[:, :-1] * z[:, 1:]).mean(0) * x.shape[0] / (x.shape[0] - 1)


def test_smooth_1d_is_correlated_in_time_and_centred_on_the_bump():
    d = smooth_1d(400, 60, _g(1))
    x = d.positions[..., 0]
    assert _lag1_corr(x).min() > 0.95
    s = torch.linspace(0, 1, 60, dtype=torch.float64)
    # deviations have mean zero; with K = 400 and std <= 0.2 the sample mean is within 0.05
    torch.testing.assert_close(x.mean(0), torch.sin(math.pi * s), rtol=0, atol=0.05)


def test_half_smooth_half_rough_halves():
    T = 60
    d = half_smooth_half_rough(400, T, _g(2), D=2, amplitude=0.2, rough_std=0.3)
    for j in range(2):
        x = d.positions[..., j]
        r = _lag1_corr(x)
        assert r[: T // 2 - 1].min() > 0.95  # pairs inside the smooth half
        assert r[T // 2 :].abs().max() < 0.25  # pairs inside the rough half
        torch.testing.assert_close(
            x[:, T // 2 :].std(0).mean(), torch.tensor(0.3, dtype=torch.float64), rtol=0.05, atol=0
        )
    # the two DoFs are drawn independently
    assert (d.positions[..., 0] - d.positions[..., 1]).abs().max() > 1e-3


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: smooth_1d(1, 10, _g(0)), "K"),
        (lambda: smooth_1d(3, 1, _g(0)), "points"),
        (lambda: smooth_1d(3, 10, 0), "torch.Generator"),
        (lambda: half_smooth_half_rough(3, 10, _g(0), D=0), "D"),
    ],
)
def test_bad_arguments(call, match):
    with pytest.raises(UserInputError, match=match):
        call()
