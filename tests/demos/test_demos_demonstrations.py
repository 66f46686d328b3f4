"""Demonstrations dataclass: properties, flattening order, conversion, validation."""

import pytest
import torch

from torch_demoopt.demos import Demonstrations, default_dof_names
from torch_demoopt.errors import UserInputError


def _demos(K=3, T=5, D=2, dtype=torch.float64, **kw):
    x = torch.arange(K * T * D, dtype=dtype).reshape(K, T, D)
    return Demonstrations(positions=x, **kw)


def test_properties_and_defaults():
    d = _demos(3, 5, 2)
    assert (d.K, d.T, d.D, len(d)) == (3, 5, 2, 3)
    assert d.names == ["demo_0", "demo_1", "demo_2"]
    assert d.dof_names == ["x", "y"]
    assert d.units == "a.u."
    torch.testing.assert_close(d.phase, torch.linspace(0, 1, 5, dtype=torch.float64))
    assert default_dof_names(3) == ["x", "y", "z"]
    assert default_dof_names(7) == [f"q{i}" for i in range(1, 8)]
    assert _demos(2, 3, 4).dof_names == ["q1", "q2", "q3", "q4"]


def test_flat_is_time_major():
    d = _demos(3, 4, 2)
    f = d.flat()
    assert f.shape == (3, 8)
    for k in range(3):
        for t in range(4):
            for j in range(2):
                assert f[k, t * 2 + j] == d.positions[k, t, j]


def test_to_changes_dtype_and_keeps_labels():
    d = _demos(units="mm", source="x.npz", names=["a", "b", "c"])
    e = d.to(dtype=torch.float32)
    assert e.positions.dtype == torch.float32
    assert (e.names, e.dof_names, e.units, e.source) == (["a", "b", "c"], ["x", "y"], "mm", "x.npz")
    assert d.positions.dtype == torch.float64
    e.names.append("z")  # the copy owns its lists
    assert d.names == ["a", "b", "c"]
    torch.testing.assert_close(e.positions, d.positions.float(), rtol=0, atol=0)
    assert d.to(device="cpu").positions.device.type == "cpu"


def test_resample_linear_is_exact():
    q = torch.linspace(0, 1, 6, dtype=torch.float64)
    x = torch.stack([torch.stack([k + q, 2 * k - 3 * q], dim=1) for k in range(3)])
    d = Demonstrations(x, units="m", source="s")
    r = d.resample(11)
    assert (r.K, r.T, r.D, r.units, r.source) == (3, 11, 2, "m", "s")
    q2 = torch.linspace(0, 1, 11, dtype=torch.float64)
    expected = torch.stack([torch.stack([k + q2, 2 * k - 3 * q2], dim=1) for k in range(3)])
    torch.testing.assert_close(r.positions, expected, rtol=0, atol=1e-12)
    assert d.T == 6


def test_resample_float32_stays_float32():
    assert _demos(dtype=torch.float32).resample(9).positions.dtype == torch.float32


@pytest.mark.parametrize(
    "x, kw, match",
    [
        (torch.zeros(1, 5, 2), {}, "1 demonstration"),
        (torch.zeros(3, 1, 2), {}, "T = 1"),
        (torch.zeros(3, 5), {}, r"\(K, T, D\)"),
        (torch.zeros(3, 5, 2, dtype=torch.int64), {}, "floating"),
        (torch.zeros(3, 5, 2), {"names": ["a", "b"]}, "2 names for 3"),
        (torch.zeros(3, 5, 2), {"dof_names": ["x"]}, "1 dof_names"),
        ([[[0.0]]], {}, "torch.Tensor"),
    ],
)
def test_validation(x, kw, match):
    with pytest.raises(UserInputError, match=match):
        Demonstrations(x, **kw)


def test_non_finite_names_demo_and_source():
    x = torch.zeros(3, 5, 2)
    x[2, 4, 1] = float("nan")
    with pytest.raises(UserInputError, match=r"demo 2 \(c\) \(source: f.npz\).*step 4, DoF 1"):
        Demonstrations(x, names=["a", "b", "c"], source="f.npz")
