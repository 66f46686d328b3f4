"""Planar2Link: FK against closed forms, IK round trips, Jacobian, input errors."""

import math

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import Planar2Link

# Unequal lengths so that swapping l1 and l2 anywhere shows up.
L1, L2 = 1.0, 0.5


@pytest.fixture
def arm():
    return Planar2Link(l1=L1, l2=L2)


@pytest.mark.parametrize(
    "q, tip, elbow",
    [
        ((0.0, 0.0), (L1 + L2, 0.0), (L1, 0.0)),
        ((math.pi / 2, 0.0), (0.0, L1 + L2), (0.0, L1)),
        ((0.0, math.pi / 2), (L1, L2), (L1, 0.0)),
        ((math.pi / 2, -math.pi / 2), (L2, L1), (0.0, L1)),
        ((math.pi, math.pi), (-L1 + L2, 0.0), (-L1, 0.0)),
        (
            (math.pi / 4, 0.0),
            ((L1 + L2) / math.sqrt(2), (L1 + L2) / math.sqrt(2)),
            (L1 / math.sqrt(2), L1 / math.sqrt(2)),
        ),
    ],
)
def test_fk_known_angles(arm, q, tip, elbow):
    q = torch.tensor(q, dtype=torch.float64)
    pts = arm.link_positions(q)
    assert pts.shape == (3, 2)
    torch.testing.assert_close(pts[0], torch.zeros(2, dtype=torch.float64), atol=0, rtol=0)
    torch.testing.assert_close(pts[1], torch.tensor(elbow, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(
        arm.fk(q), torch.tensor(tip, dtype=torch.float64), atol=1e-12, rtol=0
    )


def test_fk_batched_matches_loop_and_keeps_shape(arm):
    g = torch.Generator().manual_seed(0)
    q = torch.rand(4, 5, 2, generator=g, dtype=torch.float64) * 6 - 3  # (N, T, D)
    out = arm.fk(q)
    assert out.shape == (4, 5, 2)
    assert arm.link_positions(q).shape == (4, 5, 3, 2)
    loop = torch.stack([torch.stack([arm.fk(q[n, t]) for t in range(5)]) for n in range(4)])
    torch.testing.assert_close(out, loop, atol=0, rtol=0)
    # link lengths are preserved: |elbow - base| = l1, |tip - elbow| = l2
    pts = arm.link_positions(q)
    torch.testing.assert_close(
        (pts[..., 1, :] - pts[..., 0, :]).norm(dim=-1),
        torch.full((4, 5), L1, dtype=torch.float64),
        atol=1e-12,
        rtol=0,
    )
    torch.testing.assert_close(
        (pts[..., 2, :] - pts[..., 1, :]).norm(dim=-1),
        torch.full((4, 5), L2, dtype=torch.float64),
        atol=1e-12,
        rtol=0,
    )


@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-10), (torch.float32, 1e-4)])
def test_ik_recovers_joint_angles(dtype, tol):
    g = torch.Generator().manual_seed(1)
    n = 200
    q1 = (torch.rand(n, generator=g, dtype=torch.float64) * 2 - 1) * 3.0
    mag = 0.1 + torch.rand(n, generator=g, dtype=torch.float64) * (math.pi - 0.2)
    for elbow, sign in (("down", 1.0), ("up", -1.0)):
        arm = Planar2Link(l1=L1, l2=L2, elbow=elbow)
        q = torch.stack([q1, sign * mag], dim=-1).to(dtype)
        q_back = arm.ik(arm.fk(q))
        assert q_back.dtype == dtype
        torch.testing.assert_close(q_back, q, atol=tol, rtol=0)


def test_ik_round_trip_positions_both_elbows():
    g = torch.Generator().manual_seed(2)
    arm = Planar2Link(l1=L1, l2=L2)
    # points uniformly in angle, radius inside the annulus [0.5, 1.5]
    r = 0.5 + torch.rand(3, 50, generator=g, dtype=torch.float64) * 1.0
    a = torch.rand(3, 50, generator=g, dtype=torch.float64) * 2 * math.pi
    p = torch.stack([r * torch.cos(a), r * torch.sin(a)], dim=-1)  # (3, 50, 2)
    q_up = arm.ik(p, elbow="up")
    q_down = arm.ik(p, elbow="down")
    assert q_up.shape == (3, 50, 2)
    assert bool((q_up[..., 1] <= 0).all()) and bool((q_down[..., 1] >= 0).all())
    torch.testing.assert_close(arm.fk(q_up), p, atol=1e-10, rtol=0)
    torch.testing.assert_close(arm.fk(q_down), p, atol=1e-10, rtol=0)


def test_elbow_up_means_elbow_above_for_target_on_the_right():
    arm = Planar2Link(l1=1.0, l2=1.0, elbow="up")
    q = arm.ik(torch.tensor([1.0, 0.0], dtype=torch.float64))
    # equilateral geometry: q1 = +60 deg, q2 = -120 deg, elbow at (0.5, sqrt(3)/2)
    torch.testing.assert_close(
        q, torch.tensor([math.pi / 3, -2 * math.pi / 3], dtype=torch.float64), atol=1e-12, rtol=0
    )
    elbow = arm.link_positions(q)[1]
    torch.testing.assert_close(
        elbow, torch.tensor([0.5, math.sqrt(3) / 2], dtype=torch.float64), atol=1e-12, rtol=0
    )
    q_down = arm.ik(torch.tensor([1.0, 0.0], dtype=torch.float64), elbow="down")
    torch.testing.assert_close(
        q_down,
        torch.tensor([-math.pi / 3, 2 * math.pi / 3], dtype=torch.float64),
        atol=1e-12,
        rtol=0,
    )


def test_ik_accepts_the_workspace_boundary(arm):
    p = arm.fk(torch.tensor([[0.3, 0.0], [-1.2, math.pi]], dtype=torch.float64))
    q = arm.ik(p)
    torch.testing.assert_close(arm.fk(q), p, atol=1e-7, rtol=0)
    torch.testing.assert_close(
        q[0], torch.tensor([0.3, 0.0], dtype=torch.float64), atol=1e-7, rtol=0
    )


def test_ik_unreachable_names_the_index(arm):
    p = torch.zeros(2, 3, 2, dtype=torch.float64)
    p[..., 0] = 1.0
    p[1, 2] = torch.tensor([3.0, 0.0])  # beyond l1 + l2 = 1.5
    p[0, 1] = torch.tensor([0.1, 0.1])  # inside the inner radius |l1 - l2| = 0.5
    with pytest.raises(UserInputError, match=r"\(0, 1\), \(1, 2\)"):
        arm.ik(p)
    with pytest.raises(UserInputError, match="unreachable"):
        arm.ik(torch.tensor([0.0, 2.0]))


def test_jacobian_matches_finite_differences_and_autograd(arm):
    g = torch.Generator().manual_seed(3)
    q = torch.rand(6, 2, generator=g, dtype=torch.float64) * 6 - 3
    J = arm.jacobian(q)
    assert J.shape == (6, 2, 2)
    h = 1e-6
    fd = torch.stack(
        [
            (arm.fk(q + h * e) - arm.fk(q - h * e)) / (2 * h)
            for e in torch.eye(2, dtype=torch.float64)
        ],
        dim=-1,
    )
    torch.testing.assert_close(J, fd, atol=1e-8, rtol=0)
    auto = torch.stack([torch.autograd.functional.jacobian(arm.fk, qi) for qi in q])
    torch.testing.assert_close(J, auto, atol=1e-12, rtol=0)


def test_ik_gradcheck_inside_workspace(arm):
    p = torch.tensor([[0.9, 0.4], [-0.3, 1.0]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(arm.ik, (p,))


def test_float32_follows_input(arm):
    q = torch.tensor([[0.2, -0.4]], dtype=torch.float32)
    assert arm.fk(q).dtype == torch.float32
    assert arm.jacobian(q).dtype == torch.float32
    torch.testing.assert_close(arm.fk(q).double(), arm.fk(q.double()), atol=1e-6, rtol=0)


def test_limits_default_and_custom():
    lo, hi = Planar2Link().limits
    torch.testing.assert_close(lo, torch.tensor([-math.pi, -math.pi], dtype=torch.float64))
    torch.testing.assert_close(hi, torch.tensor([math.pi, math.pi], dtype=torch.float64))
    lo, hi = Planar2Link(limits=((-1.0, 0.0), (1.0, 2.5))).limits
    torch.testing.assert_close(lo, torch.tensor([-1.0, 0.0], dtype=torch.float64))
    torch.testing.assert_close(hi, torch.tensor([1.0, 2.5], dtype=torch.float64))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(l1=0.0), "l1"),
        (dict(l2=-1.0), "l2"),
        (dict(l1=float("nan")), "l1"),
        (dict(elbow="left"), "elbow"),
        (dict(limits=((1.0, 0.0), (0.0, 1.0))), "lower < upper"),
        (dict(limits=(1.0, 2.0)), "limits"),
    ],
)
def test_bad_construction(kwargs, match):
    with pytest.raises(UserInputError, match=match):
        Planar2Link(**kwargs)


def test_bad_shapes(arm):
    with pytest.raises(UserInputError, match=r"\(\.\.\., 2\)"):
        arm.fk(torch.zeros(4, 3))
    with pytest.raises(UserInputError, match=r"\(\.\.\., 2\)"):
        arm.ik(torch.zeros(4, 3))
    with pytest.raises(UserInputError, match="elbow"):
        arm.ik(torch.tensor([1.0, 0.0]), elbow="sideways")


def test_list_input_becomes_float64(arm):
    assert arm.fk([0.0, 0.0]).dtype == torch.float64
    torch.testing.assert_close(
        arm.ik([L1 + L2, 0.0]), torch.zeros(2, dtype=torch.float64), atol=1e-7, rtol=0
    )
