"""A set of time-normalised demonstrations and the phase resampling that produces it.

The thesis works on K demonstrated trajectories of equal length T ("Working on K demonstrated
trajectories ...", Sec. 3.1.3; tau_i = (x_i, y_i), i = 1..T, Sec. 3.3.1) and fits one Gaussian
d(x; Theta_D) over them (eq. 3.1, Sec. 3.1.3). Recorded demonstrations differ in length and
duration, so each one is mapped onto a phase z in [0, 1] that runs over its own duration -- the
monotonically increasing phase z(t) of ProMPs (eq. 2.11) -- and sampled at T equally spaced
phases by linear interpolation.

Shapes: demos `(K, T, D)`; flattened demos `(K, T*D)` are time-major, index `t*D + d`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError

__all__ = ["Demonstrations", "check_demo", "default_dof_names", "resample_to_phase"]


def default_dof_names(D: int) -> list[str]:
    """Names for D degrees of freedom: ``x, y, z`` for D <= 3, else ``q1 .. qD``."""
    if D <= 3:
        return ["x", "y", "z"][:D]
    return [f"q{i + 1}" for i in range(D)]


def _label(names: Sequence[str] | None, k: int) -> str:
    if names is not None and k < len(names):
        return f"demo {k} ({names[k]})"
    return f"demo {k}"


def _check_points(points: object) -> int:
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise UserInputError(
            f"points (task.points) must be an integer >= 2 (number of time steps T), got "
            f"{points!r}."
        )
    return points


def _row(r: int) -> str:
    return f"row {r} (0-based)"


def check_demo(
    x: Tensor,
    times: Tensor | None,
    label: str,
    row: Callable[[int], str] = _row,
) -> Tensor:
    """Check one recorded demo and return its ``(L,)`` float64 phase in [0, 1].

    Args:
        x: ``(L, D)`` positions [any unit].
        times: None (phase uniform by index) or ``(L,)`` time stamps [any unit].
        label: names the demo in error messages (``"demos.npz:demo_3"``).
        row: maps a 0-based sample index to how the user finds it (``"line 12"``).

    Raises:
        UserInputError: fewer than 2 samples, non-finite values, time stamps that do not
            match in number, are not finite or are not strictly increasing.
    """
    L = x.shape[0]
    if L < 2:
        raise UserInputError(
            f"{label}: has {L} sample(s); a demonstration needs at least 2 to be resampled."
        )
    bad = (~torch.isfinite(x)).nonzero()
    if bad.numel():
        r, d = int(bad[0, 0]), int(bad[0, 1])
        raise UserInputError(
            f"{label}: value at {row(r)}, column {d} is {x[r, d].item()}; demonstrations "
            f"must be finite (fill or drop missing samples)."
        )
    if times is None:
        return torch.arange(L, dtype=torch.float64) / (L - 1)
    t = torch.as_tensor(times).detach().to("cpu", torch.float64).reshape(-1)
    if t.numel() != L:
        raise UserInputError(
            f"{label}: has {L} samples but {t.numel()} time stamps; give one time per sample."
        )
    bad = (~torch.isfinite(t)).nonzero()
    if bad.numel():
        r = int(bad[0, 0])
        raise UserInputError(
            f"{label}: time at {row(r)} is {t[r].item()}; time stamps must be finite."
        )
    bad = (t[1:] <= t[:-1]).nonzero()
    if bad.numel():
        r = int(bad[0, 0]) + 1
        raise UserInputError(
            f"{label}: time stamps must be strictly increasing, but {row(r)} has "
            f"t = {t[r].item()!r} after t = {t[r - 1].item()!r}; sort the samples or drop "
            f"repeated time stamps."
        )
    # float64 and relative to the start: absolute clock times (e.g. Unix seconds) would lose
    # all resolution in float32.
    return (t - t[0]) / (t[-1] - t[0])


def resample_to_phase(
    trajectories: Sequence[Tensor],
    points: int,
    times: Sequence[Tensor | None] | None = None,
    *,
    names: Sequence[str] | None = None,
) -> Tensor:
    """Time-normalise ragged demonstrations onto `points` equally spaced phases.

    Each demonstration's phase runs from 0 at its first to 1 at its last sample -- by its
    time stamps if given, else uniformly by sample index -- and the positions are linearly
    interpolated at ``linspace(0, 1, points)``. First and last samples are kept exactly.

    Args:
        trajectories: K tensors, each ``(L_k, D)`` positions [any unit, kept]; ``L_k >= 2``,
            ragged lengths allowed, equal D. A ``(L_k,)`` tensor is read as D = 1.
        points: T, number of output time steps (>= 2).
        times: None, or K tensors ``(L_k,)`` time stamps [any unit] of the samples, strictly
            increasing; an entry may be None (uniform by index for that demo).
        names: optional K labels used in error messages (e.g. file names).

    Returns:
        ``(K, T, D)`` positions; floating dtype and device of the first trajectory (dtypes
        of the others are promoted; integer input becomes float64).

    Raises:
        UserInputError: empty list, fewer than 2 samples, differing D, non-finite values,
            time stamps that do not match in number or are not strictly increasing.
    """
    T = _check_points(points)
    trajs = list(trajectories)
    K = len(trajs)
    if K == 0:
        raise UserInputError("resample_to_phase: got no trajectories; give at least one.")
    if times is not None and len(times) != K:
        raise UserInputError(
            f"resample_to_phase: {K} trajectories but {len(times)} time arrays; give one per "
            f"trajectory (or None)."
        )

    xs: list[Tensor] = []
    for k, x in enumerate(trajs):
        x = torch.as_tensor(x)
        if x.ndim == 1:
            x = x[:, None]
        if x.ndim != 2:
            raise UserInputError(
                f"{_label(names, k)}: expected positions of shape (L, D), got {tuple(x.shape)}."
            )
        if xs and x.shape[1] != xs[0].shape[1]:
            raise UserInputError(
                f"{_label(names, k)}: has D = {x.shape[1]} degrees of freedom but "
                f"{_label(names, 0)} has D = {xs[0].shape[1]}; all demos need the same DoFs."
            )
        xs.append(x)

    dtype = xs[0].dtype
    for x in xs[1:]:
        dtype = torch.promote_types(dtype, x.dtype)
    if not dtype.is_floating_point:
        dtype = torch.float64
    device = xs[0].device
    xs = [x.to(device=device, dtype=dtype) for x in xs]

    phases = [
        check_demo(x, None if times is None else times[k], _label(names, k))
        for k, x in enumerate(xs)
    ]

    # Batched over demos: pad to the longest demo. Padded phases are +inf so that
    # searchsorted never lands in the padding; indices are clamped per demo anyway.
    lengths = torch.tensor([x.shape[0] for x in xs], device=device)
    L_max, D = int(lengths.max()), xs[0].shape[1]
    s = torch.full((K, L_max), float("inf"), dtype=torch.float64, device=device)
    X = xs[0].new_zeros((K, L_max, D))
    for k, (x, p) in enumerate(zip(xs, phases, strict=True)):
        s[k, : x.shape[0]] = p.to(device)
        X[k, : x.shape[0]] = x
    q = torch.linspace(0.0, 1.0, T, dtype=torch.float64, device=device)
    q = q.expand(K, T).contiguous()  # (K, T)
    lo = torch.searchsorted(s, q, right=True) - 1
    lo = torch.minimum(lo.clamp_min(0), (lengths - 2)[:, None])  # (K, T), in [0, L_k - 2]
    s0, s1 = s.gather(1, lo), s.gather(1, lo + 1)
    w = ((q - s0) / (s1 - s0)).to(dtype)  # (K, T)
    x0 = X.gather(1, lo[..., None].expand(K, T, D))  # (K, T, D)
    x1 = X.gather(1, (lo + 1)[..., None].expand(K, T, D))
    # lerp is exact at w = 0 and w = 1, so sample points that fall on a phase are kept.
    return torch.lerp(x0, x1, w[..., None])


@dataclass
class Demonstrations:
    """K time-normalised demonstrations of T steps and D degrees of freedom.

    Attributes:
        positions: ``(K, T, D)`` positions at phases ``linspace(0, 1, T)`` [``units``].
        names: K labels, one per demo (e.g. ``"walk.csv"``, ``"demos.npz:demo_3"``);
            default ``demo_0 .. demo_{K-1}``.
        dof_names: D labels of the degrees of freedom; default ``x, y, z`` (D <= 3) or
            ``q1 .. qD``.
        units: unit of ``positions`` as given by the source (``"mm"``, ``"m"``, ``"rad"``,
            ``"a.u."``); never converted.
        source: where the demos came from (a path, ``"lasa:heee"``, ``"synthetic:..."``).

    Raises:
        UserInputError: positions not a floating ``(K, T, D)`` tensor, non-finite values,
            K < 2, T < 2, or names / dof_names of the wrong length.
    """

    positions: Tensor
    names: list[str] | None = None
    dof_names: list[str] | None = None
    units: str = "a.u."
    source: str = ""

    def __post_init__(self) -> None:
        where = f" (source: {self.source})" if self.source else ""
        x = self.positions
        if not isinstance(x, Tensor):
            raise UserInputError(f"Demonstrations.positions must be a torch.Tensor{where}.")
        if x.ndim != 3:
            raise UserInputError(
                f"Demonstrations.positions must have shape (K, T, D), got {tuple(x.shape)}{where}."
            )
        if not x.dtype.is_floating_point:
            raise UserInputError(
                f"Demonstrations.positions must be floating point, got {x.dtype}{where}."
            )
        K, T, D = x.shape
        if K < 2:
            raise UserInputError(
                f"got {K} demonstration(s){where}; at least 2 are needed to estimate a "
                f"distribution over trajectories."
            )
        if T < 2:
            raise UserInputError(f"got T = {T} time step(s){where}; at least 2 are needed.")
        if D < 1:
            raise UserInputError(f"got D = 0 degrees of freedom{where}.")
        bad = (~torch.isfinite(x)).nonzero()
        if bad.numel():
            k, t, d = (int(i) for i in bad[0])
            name = f" ({self.names[k]})" if self.names and k < len(self.names) else ""
            raise UserInputError(
                f"demo {k}{name}{where}: value at step {t}, DoF {d} is {x[k, t, d].item()}; "
                f"demonstrations must be finite."
            )
        if self.names is None:
            self.names = [f"demo_{k}" for k in range(K)]
        else:
            self.names = [str(n) for n in self.names]
        if len(self.names) != K:
            raise UserInputError(f"got {len(self.names)} names for {K} demonstrations{where}.")
        if self.dof_names is None:
            self.dof_names = default_dof_names(D)
        else:
            self.dof_names = [str(n) for n in self.dof_names]
        if len(self.dof_names) != D:
            raise UserInputError(
                f"got {len(self.dof_names)} dof_names {self.dof_names} for D = {D}{where}."
            )

    @property
    def K(self) -> int:
        """Number of demonstrations."""
        return self.positions.shape[0]

    @property
    def T(self) -> int:
        """Number of time steps."""
        return self.positions.shape[1]

    @property
    def D(self) -> int:
        """Number of degrees of freedom."""
        return self.positions.shape[2]

    @property
    def phase(self) -> Tensor:
        """``(T,)`` phase in [0, 1] of each time step, dtype and device of ``positions``."""
        x = self.positions
        return torch.linspace(0.0, 1.0, self.T, dtype=x.dtype, device=x.device)

    def __len__(self) -> int:
        return self.K

    def to(
        self, dtype: torch.dtype | None = None, device: torch.device | str | None = None
    ) -> Demonstrations:
        """A copy with positions cast to `dtype` and/or moved to `device`."""
        return dataclasses.replace(
            self,
            positions=self.positions.to(dtype=dtype, device=device),
            names=list(self.names),
            dof_names=list(self.dof_names),
        )

    def flat(self) -> Tensor:
        """``(K, T*D)`` flattened demos, time-major (index ``t*D + d``)."""
        return self.positions.reshape(self.K, self.T * self.D)

    def resample(self, points: int) -> Demonstrations:
        """The same demos linearly re-interpolated at `points` equally spaced phases.

        This interpolates the current T samples, so down- then up-sampling is lossy; to get a
        different T from the recorded data, load again with ``points=T``.
        """
        x = resample_to_phase(list(self.positions), points, names=self.names)
        return dataclasses.replace(
            self, positions=x, names=list(self.names), dof_names=list(self.dof_names)
        )
