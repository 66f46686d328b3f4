"""Synthetic human-like pick-and-place wrist trajectories (seed section 4.3.2, Fig. 4.7).

The seed's demonstrations are OptiTrack recordings (120 Hz) of a marker on a human wrist
that picks a ball (6) from a table and drops it into one of five boxes (1)-(5) in a row:
nine deliveries, three each to boxes 1, 3 and 5, none to 2 and 4. This module generates
recordings of that kind from a seeded model, so the 3-D experiment runs without the data.

Frame and units: metres; the table top is the plane z = 0; the movement runs mainly along
+y (ball -> row of boxes) and the boxes sit in a row along x, as in the seed, where the
demonstrations vary mostly in x (which box) and z (how high), and y is alike for all.

Model of one demonstration k (start p0 = grasp point above the ball, goal g = drop point
above the box, u = t / duration in [0, 1], mj(s) = 10 s^3 - 15 s^4 + 6 s^5 the
minimum-jerk profile from 0 to 1):

* **timing**: duration ~ U(duration) [s], sampled at `rate` [Hz]. The hand lifts first and
  lowers last: horizontal progress h(u) = mj(clip((u - delta) / (1 - delta - eps), 0, 1))
  with onset delay delta ~ U(onset) and early arrival eps ~ U(arrival) [fraction of the
  movement].
* **path**: xy(u) = p0 + (g - p0) h(u) + b sin(pi h(u)) n, with n the unit normal of the
  ball->box direction in the xy plane and a sideways bow b ~ N(0, bow^2) [m].
* **height**: z(u) = p0_z + (g_z - p0_z) mj(u) + H bump(u^a), bump(v) = 64 v^3 (1 - v)^3
  (peak 1 at v = 1/2, zero velocity and acceleration at both ends), lift H ~ U(lift) [m]
  above the straight line, peak-time warp a ~ U(peak_warp) (a < 1: the peak comes early,
  the hand lifts quickly and lowers slowly).
* **placement**: start and goal jittered per demo by N(0, start_jitter^2) and
  N(0, goal_jitter^2) per axis [m]; the recorded marker adds white noise N(0, noise^2) [m]
  to every sample.

`pick_place_recordings` returns the ragged 120 Hz recordings with their time stamps (what a
motion-capture file holds); `pick_place_demos` time-normalises them onto T points with
`resample_to_phase`, exactly as a loaded file would be. Every random number comes from the
`torch.Generator` (float64 on its device), so a seed gives the same demos in any dtype.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_demoopt.demos.demonstrations import Demonstrations, _check_points, resample_to_phase
from torch_demoopt.errors import UserInputError

__all__ = [
    "DEFAULT_BOXES",
    "DEFAULT_START",
    "PickPlaceModel",
    "minimum_jerk",
    "pick_place_demos",
    "pick_place_recordings",
]

#: grasp point of the wrist above the ball (6) [m]
DEFAULT_START = (0.0, 0.0, 0.10)
#: drop points of the wrist above the openings of boxes 1..5 [m] (box tops at z = 0.08)
DEFAULT_BOXES = (
    (-0.24, 0.50, 0.16),
    (-0.12, 0.50, 0.16),
    (0.00, 0.50, 0.16),
    (0.12, 0.50, 0.16),
    (0.24, 0.50, 0.16),
)


def minimum_jerk(s: Tensor) -> Tensor:
    """Minimum-jerk progress 10 s^3 - 15 s^4 + 6 s^5 of s (clipped to [0, 1]), same shape."""
    s = s.clamp(0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def _range(value, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise UserInputError(
            f"PickPlaceModel.{name} must be two numbers (low, high), got {value!r}."
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise UserInputError(f"PickPlaceModel.{name} must satisfy low <= high, got {value!r}.")
    return lo, hi


@dataclass
class PickPlaceModel:
    """Variability of the demonstrations (see the module docstring for the model).

    duration: (low, high) of the movement duration [s].
    onset, arrival: (low, high) of the horizontal onset delay and early arrival
        [fraction of the movement]; onset + arrival < 1.
    bow: std of the sideways bow of the path [m].
    lift: (low, high) of the lift above the straight start-goal line [m].
    peak_warp: (low, high) of the exponent a moving the peak of the lift in time.
    start_jitter, goal_jitter: std per axis of the start and drop points [m].
    noise: std of the white marker noise per sample [m].
    """

    duration: tuple[float, float] = (1.4, 2.0)
    onset: tuple[float, float] = (0.05, 0.15)
    arrival: tuple[float, float] = (0.05, 0.15)
    bow: float = 0.03
    lift: tuple[float, float] = (0.14, 0.22)
    peak_warp: tuple[float, float] = (0.75, 1.0)
    start_jitter: float = 0.005
    goal_jitter: tuple[float, float, float] = field(default=(0.01, 0.01, 0.005))
    noise: float = 0.0005

    def validate(self) -> None:
        for name in ("duration", "onset", "arrival", "lift", "peak_warp"):
            setattr(self, name, _range(getattr(self, name), name))
        if self.duration[0] <= 0:
            raise UserInputError(f"PickPlaceModel.duration must be > 0 s, got {self.duration}.")
        if self.onset[0] < 0 or self.arrival[0] < 0 or self.onset[1] + self.arrival[1] >= 1:
            raise UserInputError(
                "PickPlaceModel.onset and .arrival must be >= 0 with onset + arrival < 1, got "
                f"onset={self.onset}, arrival={self.arrival}."
            )
        if self.peak_warp[0] <= 0:
            raise UserInputError(f"PickPlaceModel.peak_warp must be > 0, got {self.peak_warp}.")
        gj = tuple(float(v) for v in self.goal_jitter)
        if len(gj) != 3:
            raise UserInputError(f"PickPlaceModel.goal_jitter needs 3 stds (x, y, z), got {gj}.")
        self.goal_jitter = gj
        for name in ("bow", "start_jitter", "noise"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise UserInputError(f"PickPlaceModel.{name} must be a finite std >= 0, got {v}.")
        if not all(math.isfinite(v) and v >= 0 for v in gj):
            raise UserInputError(f"PickPlaceModel.goal_jitter must be finite stds >= 0, got {gj}.")


def _points3(value, what: str) -> Tensor:
    try:
        t = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise UserInputError(
            f"{what} must be numbers [x, y, z] in metres, got {value!r}."
        ) from None
    if t.ndim == 1:
        t = t[None]
    if t.ndim != 2 or t.shape[-1] != 3 or t.shape[0] < 1:
        raise UserInputError(f"{what} must be [x, y, z] points (n, 3), got shape {tuple(t.shape)}.")
    if not bool(torch.isfinite(t).all()):
        raise UserInputError(f"{what} must be finite, got {value!r}.")
    return t


def _check_boxes(boxes, demo_boxes: Sequence[int], per_box: int) -> tuple[Tensor, list[int]]:
    b = _points3(boxes, "boxes")
    try:
        ids = [int(i) for i in demo_boxes]
    except (TypeError, ValueError):
        raise UserInputError(f"demo_boxes must be box numbers, got {demo_boxes!r}.") from None
    bad = [i for i in ids if not 1 <= i <= b.shape[0]]
    if not ids or bad:
        raise UserInputError(
            f"demo_boxes {ids} must be non-empty box numbers between 1 and {b.shape[0]} "
            "(boxes are numbered from 1)."
        )
    if isinstance(per_box, bool) or not isinstance(per_box, int) or per_box < 1:
        raise UserInputError(f"per_box must be an integer >= 1, got {per_box!r}.")
    if len(ids) * per_box < 2:
        raise UserInputError("need at least 2 demonstrations (len(demo_boxes) * per_box >= 2).")
    return b, ids


def pick_place_recordings(
    generator: torch.Generator,
    *,
    start: Sequence[float] = DEFAULT_START,
    boxes: Sequence[Sequence[float]] = DEFAULT_BOXES,
    demo_boxes: Sequence[int] = (1, 3, 5),
    per_box: int = 3,
    rate: float = 120.0,
    model: PickPlaceModel | None = None,
) -> tuple[list[Tensor], list[Tensor], list[str]]:
    """Ragged motion-capture-like recordings of pick-and-place deliveries.

    Args:
        generator: source of all randomness.
        start: (3,) grasp point above the ball [m].
        boxes: (B, 3) drop points above the boxes [m]; box i is ``boxes[i - 1]``.
        demo_boxes: which boxes (1-based) are demonstrated, ``per_box`` times each.
        per_box: repetitions per demonstrated box.
        rate: sampling rate [Hz].
        model: variability of the movements (default `PickPlaceModel()`).

    Returns:
        positions: K tensors (L_k, 3) [m], float64 on the generator's device;
        times: K tensors (L_k,) [s], starting at 0;
        names: K labels ``"box<i>_rep<r>"``.
    """
    if not isinstance(generator, torch.Generator):
        raise UserInputError(
            "generator must be a torch.Generator (e.g. torch.Generator().manual_seed(0)), got "
            f"{type(generator).__name__}."
        )
    model = model or PickPlaceModel()
    model.validate()
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise UserInputError(f"rate must be a positive sampling rate [Hz], got {rate!r}.")
    goals, ids = _check_boxes(boxes, demo_boxes, per_box)
    p0 = _points3(start, "start")[0]
    dev, f64 = generator.device, torch.float64
    goals, p0 = goals.to(dev), p0.to(dev)

    def uniform(rng: tuple[float, float]) -> float:
        u = float(torch.rand((), generator=generator, dtype=f64, device=dev))
        return rng[0] + (rng[1] - rng[0]) * u

    def normal(shape, std) -> Tensor:
        std = torch.as_tensor(std, dtype=f64, device=dev)
        return torch.randn(shape, generator=generator, dtype=f64, device=dev) * std

    positions, times, names = [], [], []
    for box in ids:
        for rep in range(per_box):
            duration = uniform(model.duration)
            delta, eps = uniform(model.onset), uniform(model.arrival)
            bow = float(normal((), model.bow))
            lift = uniform(model.lift)
            warp = uniform(model.peak_warp)
            s0 = p0 + normal(3, model.start_jitter)
            g = goals[box - 1] + normal(3, model.goal_jitter)

            n = int(math.floor(duration * rate + 1e-9)) + 1
            t = torch.arange(n, dtype=f64, device=dev) / rate  # (L,) [s]
            u = t / t[-1]
            h = minimum_jerk((u - delta) / (1.0 - delta - eps))  # (L,)
            d_xy = g[:2] - s0[:2]
            normal_xy = torch.stack([-d_xy[1], d_xy[0]]) / d_xy.norm().clamp_min(1e-12)
            xy = s0[:2] + h[:, None] * d_xy + bow * torch.sin(math.pi * h)[:, None] * normal_xy
            v = u**warp
            z = s0[2] + (g[2] - s0[2]) * minimum_jerk(u) + lift * 64.0 * (v * (1.0 - v)) ** 3
            x = torch.cat([xy, z[:, None]], dim=1) + normal((n, 3), model.noise)  # (L, 3)
            positions.append(x)
            times.append(t)
            names.append(f"box{box}_rep{rep + 1}")
    return positions, times, names


def pick_place_demos(
    generator: torch.Generator,
    points: int = 15,
    *,
    start: Sequence[float] = DEFAULT_START,
    boxes: Sequence[Sequence[float]] = DEFAULT_BOXES,
    demo_boxes: Sequence[int] = (1, 3, 5),
    per_box: int = 3,
    rate: float = 120.0,
    model: PickPlaceModel | None = None,
    dtype: torch.dtype = torch.float64,
) -> Demonstrations:
    """Time-normalised pick-and-place demonstrations (default: 9 demos, 3 to each of 1, 3, 5).

    Args:
        generator: source of all randomness.
        points: T, time steps after time normalisation (the seed uses 15).
        start, boxes, demo_boxes, per_box, rate, model: as in `pick_place_recordings`.
        dtype: floating dtype of the positions.

    Returns:
        `Demonstrations` with positions (K, T, 3) [m], names ``"box<i>_rep<r>"``.
    """
    T = _check_points(points)
    x, t, names = pick_place_recordings(
        generator,
        start=start,
        boxes=boxes,
        demo_boxes=demo_boxes,
        per_box=per_box,
        rate=rate,
        model=model,
    )
    pos = resample_to_phase(x, T, t, names=names)
    return Demonstrations(
        positions=pos.to(dtype),
        names=names,
        dof_names=["x", "y", "z"],
        units="m",
        source="synthetic:pick_place",
    )
