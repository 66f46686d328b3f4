"""Normalised basis functions over a phase variable for ProMPs (seed eqs. 2.11-2.12).

A basis maps a phase ``z`` (monotone in time, usually in [0, 1]) to ``J`` basis values

    phi_i(z) = b_i(z) / sum_j b_j(z)                                   (eq. 2.11)

with either Gaussian bumps for stroke-based movements or von Mises bumps for rhythmic
movements (eq. 2.12):

    b_i^G(z)  = exp(-(z - c_i)^2 / (2 h))
    b_i^VM(z) = exp( cos(2 pi (z - c_i)) / h)

Sign note on the von Mises basis: the seed prints ``exp(-cos(2 pi (z - c_i)) / h)``, whose
peak sits half a period away from ``c_i``. We use the usual von Mises form (peak at the
centre, as in the ProMP paper the seed cites); the two differ only by shifting every centre
by 0.5, so they span the same function space.

Normalisation is computed as a softmax of ``log b_i``, so narrow widths do not underflow.
The phase derivative is analytic: with ``g_i = d log b_i / dz``,

    d phi_i / dz = phi_i * (g_i - sum_j phi_j g_j).

Velocities follow by the chain rule, ``d phi / dt = (d phi / dz) * dz/dt`` (eq. 2.11).

Shapes: ``z`` is ``(T,)``; ``__call__`` and ``derivative`` return ``(T, J)``. dtype and
device follow ``z``.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError

__all__ = [
    "Basis",
    "GaussianBasis",
    "SequenceBasis",
    "VonMisesBasis",
    "basis_from_state_dict",
    "linear_phase",
]


def linear_phase(n_steps: int, dtype: torch.dtype = torch.float64, device=None) -> Tensor:
    """Phase running linearly from 0 to 1.

    Args:
        n_steps: T, number of time steps (>= 1; a single step gets phase 0).
        dtype, device: of the returned tensor.

    Returns:
        z: (T,) phase [-], ``z[0] = 0``, ``z[-1] = 1``.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise UserInputError(
            f"linear_phase: n_steps must be a positive int, got {n_steps!r}; "
            "pass the number of time steps T."
        )
    return torch.linspace(0.0, 1.0, n_steps, dtype=dtype, device=device)


def _check_phase(z: Tensor, where: str) -> Tensor:
    if not isinstance(z, Tensor):
        z = torch.as_tensor(z)
    if not z.is_floating_point():
        z = z.to(torch.get_default_dtype())
    if z.ndim != 1:
        raise UserInputError(
            f"{where}: phase z must have shape (T,), got {tuple(z.shape)}; "
            "pass a 1-D tensor of phase values."
        )
    if not bool(torch.isfinite(z).all()):
        raise UserInputError(f"{where}: phase z contains NaN or inf; pass finite phase values.")
    return z


def _positive_float(value: Any, name: str, where: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise UserInputError(f"{where}: {name} must be a number, got {value!r}.") from None
    if not math.isfinite(out) or out <= 0.0:
        raise UserInputError(f"{where}: {name} must be finite and > 0, got {value!r}.")
    return out


def _check_n_basis(n_basis: Any, where: str) -> int:
    if isinstance(n_basis, bool) or not isinstance(n_basis, int) or n_basis < 1:
        raise UserInputError(
            f"{where}: n_basis must be a positive int, got {n_basis!r}; "
            "choose the number of basis functions per DoF (e.g. 10-30)."
        )
    return n_basis


class Basis:
    """Normalised basis ``phi(z) = softmax_i(log b_i(z))`` (eq. 2.11); subclasses give ``log b``."""

    n_basis: int

    def _log_b(self, z: Tensor, c: Tensor) -> Tensor:  # (T, J)
        raise NotImplementedError

    def _dlog_b(self, z: Tensor, c: Tensor) -> Tensor:  # (T, J)
        raise NotImplementedError

    def _centres_like(self, z: Tensor) -> Tensor:
        return self.centres.to(dtype=z.dtype, device=z.device)

    @property
    def centres(self) -> Tensor:
        """(J,) centres c_i [phase], float64 on CPU."""
        return self._centres.clone()

    def __call__(self, z: Tensor) -> Tensor:
        """Basis values.

        Args:
            z: (T,) phase [-].

        Returns:
            phi: (T, J), each row sums to 1.
        """
        z = _check_phase(z, type(self).__name__)
        c = self._centres_like(z)
        return torch.softmax(self._log_b(z, c), dim=-1)

    def derivative(self, z: Tensor) -> Tensor:
        """Analytic phase derivative of the normalised basis.

        Args:
            z: (T,) phase [-].

        Returns:
            dphi_dz: (T, J) d phi / d z [1/phase]; each row sums to 0.
        """
        z = _check_phase(z, type(self).__name__ + ".derivative")
        c = self._centres_like(z)
        phi = torch.softmax(self._log_b(z, c), dim=-1)
        g = self._dlog_b(z, c)  # (T, J)
        return phi * (g - (phi * g).sum(dim=-1, keepdim=True))

    def state_dict(self) -> dict:
        """Plain-container description, loadable with ``torch.load(weights_only=True)``."""
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Basis):
            return NotImplemented
        return type(self) is type(other) and self.state_dict() == other.state_dict()

    def __hash__(self) -> int:
        return hash((type(self).__name__, tuple(sorted(self.state_dict().items()))))


class GaussianBasis(Basis):
    """Normalised Gaussian basis for stroke-based movements (eq. 2.12, ``b^G``).

    Centres are ``J`` equally spaced points on ``[-margin, 1 + margin]`` so that the ends of
    the movement are not covered only by the flank of one bump.

    Args:
        n_basis: J, number of basis functions per DoF (>= 1; J = 1 gives phi = 1).
        width: h, the variance of each bump [phase^2]. ``None``: ``h = delta^2`` with
            ``delta`` the centre spacing, i.e. neighbouring bumps cross one standard
            deviation from their centres (smooth, and the regression stays well conditioned;
            condition number of Phi^T Phi about 1e4 for J <= 40).
        margin: how far the outer centres lie beyond [0, 1] [phase]. ``None``: half a
            nominal spacing, ``0.5 / (J - 1)``.
    """

    def __init__(self, n_basis: int, width: float | None = None, margin: float | None = None):
        where = "GaussianBasis"
        self.n_basis = _check_n_basis(n_basis, where)
        J = self.n_basis
        if margin is None:
            margin = 0.5 / (J - 1) if J > 1 else 0.0
        else:
            try:
                margin = float(margin)
            except (TypeError, ValueError):
                raise UserInputError(f"{where}: margin must be a number, got {margin!r}.") from None
            if not math.isfinite(margin) or margin <= -0.5:
                raise UserInputError(
                    f"{where}: margin must be finite and > -0.5, got {margin!r}; "
                    "use a small non-negative value such as 0.05."
                )
        self.margin = float(margin)
        if J > 1:
            self._centres = torch.linspace(-self.margin, 1.0 + self.margin, J, dtype=torch.float64)
            spacing = (1.0 + 2.0 * self.margin) / (J - 1)
        else:
            self._centres = torch.tensor([0.5], dtype=torch.float64)
            spacing = 1.0
        self.width = spacing**2 if width is None else _positive_float(width, "width h", where)

    def _log_b(self, z: Tensor, c: Tensor) -> Tensor:
        return -((z[:, None] - c) ** 2) / (2.0 * self.width)  # (T, J)

    def _dlog_b(self, z: Tensor, c: Tensor) -> Tensor:
        return -(z[:, None] - c) / self.width  # (T, J)

    def state_dict(self) -> dict:
        return {
            "kind": "gaussian",
            "n_basis": self.n_basis,
            "width": float(self.width),
            "margin": float(self.margin),
        }

    def __repr__(self) -> str:
        return (
            f"GaussianBasis(n_basis={self.n_basis}, width={self.width:.6g}, "
            f"margin={self.margin:.6g})"
        )


class VonMisesBasis(Basis):
    """Normalised von Mises basis for rhythmic movements (eq. 2.12, ``b^VM``; see the sign note
    in the module docstring). Periodic in ``z`` with period 1.

    Args:
        n_basis: J, number of basis functions (>= 1); centres ``c_i = i / J``.
        width: h [-]; the bump is ``exp(cos(2 pi (z - c)) / h)``, close to a Gaussian of
            standard deviation ``sqrt(h) / (2 pi)`` in phase. ``None``: ``h = (2 pi / J)^2``,
            i.e. that standard deviation equals the centre spacing ``1 / J``.
    """

    def __init__(self, n_basis: int, width: float | None = None):
        where = "VonMisesBasis"
        self.n_basis = _check_n_basis(n_basis, where)
        J = self.n_basis
        self._centres = torch.arange(J, dtype=torch.float64) / J
        self.width = (
            (2.0 * math.pi / J) ** 2 if width is None else _positive_float(width, "width h", where)
        )

    def _log_b(self, z: Tensor, c: Tensor) -> Tensor:
        return torch.cos(2.0 * math.pi * (z[:, None] - c)) / self.width  # (T, J)

    def _dlog_b(self, z: Tensor, c: Tensor) -> Tensor:
        return -2.0 * math.pi * torch.sin(2.0 * math.pi * (z[:, None] - c)) / self.width

    def state_dict(self) -> dict:
        return {"kind": "von_mises", "n_basis": self.n_basis, "width": float(self.width)}

    def __repr__(self) -> str:
        return f"VonMisesBasis(n_basis={self.n_basis}, width={self.width:.6g})"


class SequenceBasis(Basis):
    """Two stroke bases one after the other: ``first`` over ``z in [0, split)``, ``second``
    over ``[split, 1]`` (a sequence of two primitives, `promp.operations.sequence`).

    ``phi(z) = [phi_first(z / split), 0]`` before the split and
    ``[0, phi_second((z - split) / (1 - split))]`` from it on, so ``J = J_1 + J_2`` and the
    weights of a DoF are the first primitive's followed by the second's. The derivative
    carries the inner phases' speeds ``1 / split`` and ``1 / (1 - split)``. Its centres (for
    activations) are the parts' centres mapped the same way; the Gaussian bases' outer
    centres lie beyond their [0, 1], so near the split the two parts' centres interleave and
    an order by centres (`promp.operations.coactivate`) is temporal only up to that margin.

    Args:
        first, second: the parts, Gaussian or sequence bases (not rhythmic).
        split: the phase where the second part starts, in (0, 1) [-].
    """

    def __init__(self, first: Basis, second: Basis, split: float):
        where = "SequenceBasis"
        for name, part in (("first", first), ("second", second)):
            if not isinstance(part, Basis) or isinstance(part, VonMisesBasis):
                raise UserInputError(
                    f"{where}: {name} must be a stroke basis (GaussianBasis or SequenceBasis), "
                    f"got {type(part).__name__}; a rhythmic primitive has no end to continue from."
                )
        split = _positive_float(split, "split", where)
        if not split < 1.0:
            raise UserInputError(f"{where}: split must lie in (0, 1), got {split!r}.")
        self.first, self.second, self.split = first, second, split
        self.n_basis = first.n_basis + second.n_basis
        self._centres = torch.cat([first.centres * split, split + second.centres * (1.0 - split)])

    def _parts(self, z: Tensor, derivative: bool) -> Tensor:
        z = _check_phase(z, "SequenceBasis")
        r = self.split
        late = z >= r
        z1 = (z / r).clamp(max=1.0)
        z2 = ((z - r) / (1.0 - r)).clamp(min=0.0)
        if derivative:
            a, b = self.first.derivative(z1) / r, self.second.derivative(z2) / (1.0 - r)
        else:
            a, b = self.first(z1), self.second(z2)
        return torch.cat([a * ~late[:, None], b * late[:, None]], dim=-1)

    def __call__(self, z: Tensor) -> Tensor:
        return self._parts(z, derivative=False)

    def derivative(self, z: Tensor) -> Tensor:
        return self._parts(z, derivative=True)

    def state_dict(self) -> dict:
        return {
            "kind": "sequence",
            "n_basis": self.n_basis,
            "first": self.first.state_dict(),
            "second": self.second.state_dict(),
            "split": float(self.split),
        }

    def __hash__(self) -> int:
        return hash(repr(self.state_dict()))

    def __repr__(self) -> str:
        return f"SequenceBasis({self.first!r}, {self.second!r}, split={self.split:.6g})"


def basis_from_state_dict(d: dict) -> Basis:
    """Rebuild a basis from ``Basis.state_dict()``.

    Args:
        d: dict with ``kind`` ("gaussian", "von_mises" or "sequence"), ``n_basis``,
            ``width`` and, for the Gaussian basis, ``margin`` (a sequence: ``first``,
            ``second``, ``split``).
    """
    where = "basis_from_state_dict"
    if not isinstance(d, dict) or "kind" not in d:
        raise UserInputError(
            f"{where}: expected a dict with a 'kind' key, got {type(d).__name__}; "
            "pass the output of Basis.state_dict()."
        )
    kind = d["kind"]
    try:
        if kind == "gaussian":
            return GaussianBasis(int(d["n_basis"]), width=d["width"], margin=d["margin"])
        if kind == "von_mises":
            return VonMisesBasis(int(d["n_basis"]), width=d["width"])
        if kind == "sequence":
            return SequenceBasis(
                basis_from_state_dict(d["first"]), basis_from_state_dict(d["second"]), d["split"]
            )
    except KeyError as err:
        raise UserInputError(
            f"{where}: basis state dict of kind {kind!r} lacks key {err.args[0]!r}."
        ) from None
    raise UserInputError(
        f"{where}: unknown basis kind {kind!r}; expected 'gaussian', 'von_mises' or 'sequence'."
    )
