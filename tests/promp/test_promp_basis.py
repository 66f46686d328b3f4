"""Tests for the normalised Gaussian / von Mises bases (seed eqs. 2.11-2.12)."""

import math

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.errors import UserInputError
from torch_demoopt.promp import GaussianBasis, VonMisesBasis, basis_from_state_dict, linear_phase

BASES = [
    GaussianBasis(1),
    GaussianBasis(5),
    GaussianBasis(12, width=0.002, margin=0.0),
    GaussianBasis(30),
    VonMisesBasis(1),
    VonMisesBasis(6),
    VonMisesBasis(15, width=0.05),
]


@pytest.mark.parametrize("basis", BASES, ids=repr)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_rows_sum_to_one_and_shape(basis, dtype):
    z = torch.linspace(-0.3, 1.3, 57, dtype=dtype)
    phi = basis(z)
    assert phi.shape == (57, basis.n_basis)
    assert phi.dtype == dtype
    assert bool((phi >= 0).all())
    assert_close(phi.sum(dim=1), torch.ones(57, dtype=dtype), atol=1e-6, rtol=0)
    dphi = basis.derivative(z)
    assert dphi.shape == (57, basis.n_basis)
    assert dphi.dtype == dtype
    assert_close(dphi.sum(dim=1), torch.zeros(57, dtype=dtype), atol=1e-4, rtol=0)


def test_gaussian_matches_explicit_formula():
    J, h = 7, 0.01
    basis = GaussianBasis(J, width=h, margin=0.1)
    c = torch.linspace(-0.1, 1.1, J, dtype=torch.float64)
    z = torch.rand(40, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    b = torch.exp(-((z[:, None] - c[None, :]) ** 2) / (2 * h))
    assert_close(basis(z), b / b.sum(dim=1, keepdim=True), atol=1e-12, rtol=1e-10)
    assert_close(basis.centres, c, atol=1e-15, rtol=0)


def test_von_mises_matches_explicit_formula_and_is_periodic():
    J, h = 5, 0.3
    basis = VonMisesBasis(J, width=h)
    c = torch.arange(J, dtype=torch.float64) / J
    z = torch.linspace(0, 1, 33, dtype=torch.float64)
    b = torch.exp(torch.cos(2 * math.pi * (z[:, None] - c[None, :])) / h)
    assert_close(basis(z), b / b.sum(dim=1, keepdim=True), atol=1e-12, rtol=1e-10)
    assert_close(basis(z + 1.0), basis(z), atol=1e-12, rtol=0)
    assert_close(basis.derivative(z + 1.0), basis.derivative(z), atol=1e-10, rtol=0)
    # each bump peaks at its own centre (usual von Mises sign, see module docstring)
    assert basis(c).argmax(dim=1).tolist() == list(range(J))


def test_defaults():
    J = 11
    g = GaussianBasis(J)
    margin = 0.5 / (J - 1)
    spacing = (1 + 2 * margin) / (J - 1)
    assert g.margin == pytest.approx(margin)
    assert g.width == pytest.approx(spacing**2)
    assert float(g.centres[0]) == pytest.approx(-margin)
    assert float(g.centres[-1]) == pytest.approx(1 + margin)
    v = VonMisesBasis(J)
    assert v.width == pytest.approx((2 * math.pi / J) ** 2)
    z = linear_phase(4)
    assert_close(z, torch.tensor([0, 1 / 3, 2 / 3, 1], dtype=torch.float64))


@pytest.mark.parametrize("basis", BASES, ids=repr)
def test_derivative_matches_autograd(basis):
    z = torch.linspace(-0.2, 1.2, 23, dtype=torch.float64)
    # phi(z)[t] depends on z[t] only, so the Jacobian's diagonal is d phi / dz
    jac = torch.autograd.functional.jacobian(basis, z)  # (T, J, T)
    expected = torch.diagonal(jac, dim1=0, dim2=2).T  # (T, J)
    assert_close(basis.derivative(z), expected, atol=1e-10, rtol=1e-8)


def test_derivative_gradcheck():
    basis = GaussianBasis(6)
    z = torch.linspace(0, 1, 9, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(basis.derivative, (z,))


def test_single_basis_is_constant():
    z = torch.linspace(0, 1, 10, dtype=torch.float64)
    for basis in (GaussianBasis(1), VonMisesBasis(1)):
        assert_close(basis(z), torch.ones(10, 1, dtype=torch.float64))
        assert_close(basis.derivative(z), torch.zeros(10, 1, dtype=torch.float64))


def test_narrow_width_does_not_underflow():
    basis = GaussianBasis(10, width=1e-6)
    z = torch.linspace(0, 1, 101, dtype=torch.float32)
    phi = basis(z)
    assert bool(torch.isfinite(phi).all())
    assert_close(phi.sum(dim=1), torch.ones(101), atol=1e-6, rtol=0)


def test_state_dict_round_trip():
    for basis in (GaussianBasis(9, width=0.02, margin=0.05), VonMisesBasis(4, width=0.7)):
        again = basis_from_state_dict(basis.state_dict())
        assert again == basis
        z = torch.linspace(0, 1, 5, dtype=torch.float64)
        assert_close(again(z), basis(z), atol=0, rtol=0)


@pytest.mark.parametrize(
    "make",
    [
        lambda: GaussianBasis(0),
        lambda: GaussianBasis(-3),
        lambda: GaussianBasis(2.5),
        lambda: GaussianBasis(True),
        lambda: GaussianBasis(5, width=0.0),
        lambda: GaussianBasis(5, width=-1.0),
        lambda: GaussianBasis(5, width=float("nan")),
        lambda: GaussianBasis(5, margin=float("inf")),
        lambda: VonMisesBasis(0),
        lambda: VonMisesBasis(4, width=-0.1),
        lambda: basis_from_state_dict({"kind": "spline", "n_basis": 3, "width": 1.0}),
        lambda: basis_from_state_dict({"kind": "gaussian", "n_basis": 3}),
        lambda: basis_from_state_dict([1, 2]),
        lambda: linear_phase(0),
    ],
)
def test_bad_construction_raises(make):
    with pytest.raises(UserInputError):
        make()


def test_bad_phase_raises():
    basis = GaussianBasis(4)
    with pytest.raises(UserInputError, match=r"shape \(T,\)"):
        basis(torch.zeros(3, 2))
    with pytest.raises(UserInputError, match="NaN or inf"):
        basis(torch.tensor([0.0, float("nan")]))
    with pytest.raises(UserInputError, match="NaN or inf"):
        basis.derivative(torch.tensor([0.0, float("inf")]))
