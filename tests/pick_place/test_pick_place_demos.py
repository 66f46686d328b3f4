"""Synthetic pick-and-place demonstrations (demos/pick_place.py): determinism, shapes, the
documented model in closed form, and bad input."""

import math

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.demos import resample_to_phase
from torch_demoopt.demos.pick_place import (
    DEFAULT_BOXES,
    DEFAULT_START,
    PickPlaceModel,
    minimum_jerk,
    pick_place_demos,
    pick_place_recordings,
)
from torch_demoopt.errors import UserInputError

F64 = torch.float64


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_default_set_shape_names_and_units():
    d = pick_place_demos(gen())
    assert d.positions.shape == (9, 15, 3)
    assert d.names == [f"box{b}_rep{r}" for b in (1, 3, 5) for r in (1, 2, 3)]
    assert d.dof_names == ["x", "y", "z"] and d.units == "m"
    assert d.positions.dtype == F64


def test_same_seed_same_demos_other_seed_differs():
    a, b = pick_place_demos(gen(3)), pick_place_demos(gen(3))
    assert torch.equal(a.positions, b.positions)
    c = pick_place_demos(gen(4))
    assert (a.positions - c.positions).abs().max() > 1e-3


def test_dtype_does_not_change_the_curves():
    a = pick_place_demos(gen(1))
    b = pick_place_demos(gen(1), dtype=torch.float32)
    assert b.positions.dtype == torch.float32
    assert_close(b.positions.double(), a.positions, rtol=0, atol=1e-6)


def test_demos_start_at_the_ball_and_end_at_their_boxes():
    d = pick_place_demos(gen(2))
    start = torch.tensor(DEFAULT_START, dtype=F64)
    boxes = torch.tensor(DEFAULT_BOXES, dtype=F64)
    # jitter 5 mm (start) / 10 mm (goal) per axis plus 0.5 mm marker noise: 5 sigma bounds
    assert (d.positions[:, 0] - start).abs().max() < 0.03
    for k, name in enumerate(d.names):
        box = int(name[3])
        assert (d.positions[k, -1] - boxes[box - 1]).abs().max() < 0.055
    # the lift goes well above start and goal
    assert (d.positions[:, :, 2].amax(1) > 0.25).all()


def test_recordings_are_sampled_at_the_rate_and_resample_like_a_file():
    x, t, names = pick_place_recordings(gen(5), rate=120.0, per_box=2, demo_boxes=(2, 4))
    assert names == ["box2_rep1", "box2_rep2", "box4_rep1", "box4_rep2"]
    for xk, tk in zip(x, t, strict=True):
        assert xk.shape == (tk.shape[0], 3)
        assert_close(tk[1:] - tk[:-1], torch.full_like(tk[1:], 1 / 120), rtol=0, atol=1e-12)
        assert 1.4 <= float(tk[-1]) <= 2.0 + 1 / 120
    d = pick_place_demos(gen(5), 15, per_box=2, demo_boxes=(2, 4))
    assert_close(d.positions, resample_to_phase(x, 15, t), rtol=0, atol=0)


def test_noise_free_model_matches_its_closed_form():
    model = PickPlaceModel(
        duration=(1.5, 1.5),
        onset=(0.1, 0.1),
        arrival=(0.2, 0.2),
        bow=0.0,
        lift=(0.2, 0.2),
        peak_warp=(1.0, 1.0),
        start_jitter=0.0,
        goal_jitter=(0.0, 0.0, 0.0),
        noise=0.0,
    )
    start, goal = (0.0, 0.0, 0.1), (0.3, 0.5, 0.2)
    x, t, _ = pick_place_recordings(
        gen(), start=start, boxes=[goal], demo_boxes=[1], per_box=2, rate=100.0, model=model
    )
    u = t[0] / t[0][-1]
    s0, g = torch.tensor(start, dtype=F64), torch.tensor(goal, dtype=F64)

    def mj(s):
        s = s.clamp(0, 1)
        return 10 * s**3 - 15 * s**4 + 6 * s**5

    h = mj((u - 0.1) / 0.7)
    xy = s0[:2] + h[:, None] * (g[:2] - s0[:2])
    z = s0[2] + (g[2] - s0[2]) * mj(u) + 0.2 * 64 * (u * (1 - u)) ** 3
    assert_close(x[0], torch.cat([xy, z[:, None]], 1), rtol=0, atol=1e-12)
    assert_close(x[0], x[1], rtol=0, atol=0)  # nothing random is left
    mid = torch.argmin((u - 0.5).abs())
    assert abs(float(u[mid]) - 0.5) < 1e-12  # 151 samples at 100 Hz over 1.5 s
    assert_close(x[0][mid, 2], s0[2] + 0.5 * (g[2] - s0[2]) + 0.2, rtol=0, atol=1e-12)


def test_sideways_bow_is_normal_to_the_ball_box_direction():
    model = PickPlaceModel(bow=0.05, start_jitter=0.0, goal_jitter=(0.0, 0.0, 0.0), noise=0.0)
    x, _, _ = pick_place_recordings(
        gen(7),
        start=(0.0, 0.0, 0.1),
        boxes=[(0.0, 0.5, 0.1)],
        demo_boxes=[1],
        per_box=3,
        model=model,
    )
    # the direction is +y, so the bow is pure x; it vanishes at both ends
    for xk in x:
        assert float(xk[:, 0].abs().max()) > 0
        assert_close(xk[[0, -1], 0], torch.zeros(2, dtype=F64), rtol=0, atol=1e-12)
        assert (xk[:, 1] >= -1e-12).all() and (xk[:, 1] <= 0.5 + 1e-12).all()


def test_minimum_jerk_profile():
    s = torch.linspace(0, 1, 11, dtype=F64, requires_grad=True)
    y = minimum_jerk(s)
    assert_close(y[[0, 5, 10]].detach(), torch.tensor([0.0, 0.5, 1.0], dtype=F64))
    (dy,) = torch.autograd.grad(y.sum(), s, create_graph=True)
    assert_close(dy[[0, -1]].detach(), torch.zeros(2, dtype=F64), rtol=0, atol=1e-12)
    assert_close(dy[5].detach(), torch.tensor(1.875, dtype=F64))  # peak speed 15/8
    assert math.isclose(float(minimum_jerk(torch.tensor(2.0))), 1.0)  # clipped


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"demo_boxes": (0, 3)}, "between 1 and 5"),
        ({"demo_boxes": (6,)}, "between 1 and 5"),
        ({"per_box": 0}, "per_box"),
        ({"demo_boxes": (1,), "per_box": 1}, "at least 2"),
        ({"rate": 0.0}, "rate"),
        ({"boxes": [[0.0, 0.5]]}, r"\(n, 3\)"),
        ({"start": [0.0, float("nan"), 0.1]}, "finite"),
        ({"model": PickPlaceModel(onset=(0.5, 0.6), arrival=(0.5, 0.5))}, "onset"),
        ({"model": PickPlaceModel(duration=(2.0, 1.0))}, "low <= high"),
        ({"model": PickPlaceModel(noise=-1.0)}, "noise"),
    ],
)
def test_bad_input_raises(kwargs, match):
    with pytest.raises(UserInputError, match=match):
        pick_place_demos(gen(), **kwargs)


def test_generator_is_required():
    with pytest.raises(UserInputError, match="torch.Generator"):
        pick_place_demos(0)
