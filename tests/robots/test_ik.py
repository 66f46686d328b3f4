"""IK of trajectories: FK -> IK -> FK round trips (iiwa DLS and the planar closed form),
warm-start continuity along a smooth path, limits, orientation targets, unreachable
targets reported through the residual, batched = per-trajectory, and input errors."""

import math

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import (
    IIWA14_URDF,
    KinematicChain,
    Planar2Link,
    ik_trajectories,
    nominal_configuration,
)

F64 = torch.float64


@pytest.fixture(scope="module")
def iiwa():
    return KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")


def random_q(chain, n, seed, shrink=0.8):
    g = torch.Generator().manual_seed(seed)
    lo, hi = chain.limits
    return shrink * (lo + (hi - lo) * torch.rand(n, chain.n_joints, generator=g, dtype=F64))


def circle_path(T=41, K=3):
    s = torch.linspace(0, 1, T, dtype=F64)
    c = torch.stack(
        [0.5 + 0.1 * torch.cos(2 * math.pi * s), 0.1 * torch.sin(2 * math.pi * s), 0.5 + 0.05 * s],
        dim=-1,
    )
    return c[None] + 0.02 * torch.arange(K, dtype=F64)[:, None, None]  # (K, T, 3)


def test_round_trip_random_configurations(iiwa):
    q_true = random_q(iiwa, 60, seed=0)
    targets = iiwa.ee_position(q_true)[:, None, :]  # (K, T=1, 3)
    res = ik_trajectories(iiwa, targets)  # from the nominal (straight, singular) start
    q, residual = res
    assert q.shape == (60, 1, 7) and residual.shape == (60, 1)
    torch.testing.assert_close(iiwa.ee_position(q), targets, atol=1e-6, rtol=0)
    torch.testing.assert_close(
        residual, (iiwa.ee_position(q) - targets).norm(dim=-1), atol=1e-15, rtol=0
    )
    assert res.max_residual < 1e-6
    lo, hi = iiwa.limits
    assert bool(((q >= lo) & (q <= hi)).all())


def test_warm_start_gives_continuous_trajectories(iiwa):
    path = circle_path()
    q0 = torch.tensor([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], dtype=F64)
    q, residual = ik_trajectories(iiwa, path, q0=q0)
    assert float(residual.max()) < 1e-6
    # the path moves ~1.6 cm per step; the joints follow with small steps and no jumps
    step = q.diff(dim=1).abs().amax()
    assert float(step) < 0.1
    # the first point starts from q0: the solution stays on q0's branch (elbow sign)
    assert bool((q[..., 3] < 0).all())


def test_stuck_sweep_is_restarted_as_a_whole(iiwa):
    # from a start bent towards +x, a path on the -x side winds A1 into its limit
    s = torch.linspace(0, 1, 15, dtype=F64)[:, None]
    a = torch.tensor([-0.6, -0.25, 0.1], dtype=F64)
    b = torch.tensor([-0.84, 0.25, 0.16], dtype=F64)
    path = (a + (b - a) * s)[None]
    q0 = torch.tensor([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], dtype=F64)
    stuck = ik_trajectories(iiwa, path, q0=q0, restarts=0)
    assert stuck.max_residual > 1e-2 and not bool(stuck.restarted.any())
    res = ik_trajectories(iiwa, path, q0=q0, generator=torch.Generator().manual_seed(0))
    assert res.max_residual < 1e-6 and res.restarted.tolist() == [True]
    assert float(res.q.diff(dim=1).abs().max()) < 0.2  # still one continuous sweep


def test_batched_equals_per_trajectory(iiwa):
    path = circle_path(T=6, K=3)
    q0 = torch.tensor([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], dtype=F64)
    q_all = ik_trajectories(iiwa, path, q0=q0).q
    for k in range(3):
        q_k = ik_trajectories(iiwa, path[k : k + 1], q0=q0).q
        torch.testing.assert_close(q_all[k : k + 1], q_k, atol=1e-9, rtol=0)


def test_orientation_target(iiwa):
    q_true = random_q(iiwa, 10, seed=4, shrink=0.6)
    T_true = iiwa.fk(q_true)  # (K, 4, 4)
    res = ik_trajectories(
        iiwa, T_true[:, None, :3, 3], orientation=T_true[:, :3, :3], q0=q_true + 0.2
    )
    T = iiwa.fk(res.q[:, 0])
    torch.testing.assert_close(T[:, :3, 3], T_true[:, :3, 3], atol=1e-6, rtol=0)
    torch.testing.assert_close(T[:, :3, :3], T_true[:, :3, :3], atol=1e-5, rtol=0)
    assert float(res.rotation_residual.max()) < 1e-5


def test_unreachable_target_reports_residual(iiwa):
    far = torch.tensor([[[2.5, 0.0, 0.36]]], dtype=F64)  # reach is 1.306 - 0.36 = 0.946 m
    res = ik_trajectories(iiwa, far)
    # best effort: arm stretched towards the target (within the limits)
    assert abs(res.max_residual - (2.5 - 0.946)) < 1e-3
    lo, hi = iiwa.limits
    assert bool(((res.q >= lo) & (res.q <= hi)).all())
    assert res.worst()[:2] == (0, 0)


def test_planar_round_trip_and_unwrap():
    arm = Planar2Link(1.0, 0.7, limits=((-2 * math.pi, -math.pi), (2 * math.pi, math.pi)))
    # a circle around the base that crosses the +-pi boundary of atan2
    s = torch.linspace(0, 1, 50, dtype=F64)
    ang = 0.7 * math.pi + 0.6 * math.pi * s
    path = torch.stack([1.2 * torch.cos(ang), 1.2 * torch.sin(ang)], dim=-1)[None]
    q, residual = ik_trajectories(arm, path)
    assert float(residual.max()) < 1e-12
    assert float(q.diff(dim=1).abs().max()) < 0.1  # no 2 pi jump
    assert float(q[0, -1, 0]) > math.pi  # unwrapped past pi
    torch.testing.assert_close(arm.fk(q), path, atol=1e-12, rtol=0)


def test_planar_unreachable_is_projected():
    arm = Planar2Link(1.0, 0.5)
    p = torch.tensor([[[2.0, 0.0], [0.1, 0.0], [1.2, 0.3]]], dtype=F64)
    q, residual = ik_trajectories(arm, p)
    want = torch.tensor([[0.5, 0.4, 0.0]], dtype=F64)  # outer 1.5, inner 0.5
    torch.testing.assert_close(residual, want, atol=1e-12, rtol=0)


def test_nominal_and_bad_inputs(iiwa):
    torch.testing.assert_close(
        nominal_configuration(iiwa), torch.zeros(7, dtype=F64), atol=0, rtol=0
    )
    with pytest.raises(UserInputError, match=r"\(K, T, 3\)"):
        ik_trajectories(iiwa, torch.zeros(4, 3, dtype=F64))
    with pytest.raises(UserInputError, match="NaN"):
        ik_trajectories(iiwa, torch.full((1, 2, 3), math.nan, dtype=F64))
    with pytest.raises(UserInputError, match="q0"):
        ik_trajectories(iiwa, circle_path(T=2, K=2), q0=torch.zeros(3, dtype=F64))
    with pytest.raises(UserInputError, match="orientation"):
        ik_trajectories(iiwa, circle_path(T=2, K=2), orientation=torch.eye(2, dtype=F64))
    with pytest.raises(UserInputError, match="planar"):
        ik_trajectories(
            Planar2Link(), torch.zeros(1, 2, 2, dtype=F64) + 1, orientation=torch.eye(3)
        )
