"""Whole-arm obstacle reward and collision check, joint-limit cut / rate / penalty: values
against hand computations, an arm posed into a box (hand clear, arm colliding), and
input errors."""

import math

import pytest
import torch

from torch_demoopt.costs.joint_limits import (
    JointLimitReward,
    clip_to_limits,
    joint_limit_rate,
    within_limits,
)
from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.costs.robot_obstacle import (
    RobotObstacleReward,
    robot_clearance,
    robot_collision_free,
)
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import (
    IIWA14_SPHERES,
    IIWA14_URDF,
    KinematicChain,
    Planar2Link,
    RobotSpheres,
)
from torch_demoopt.scene import Box, Scene, Sphere

F64 = torch.float64


@pytest.fixture(scope="module")
def iiwa():
    return KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")


@pytest.fixture(scope="module")
def spheres(iiwa):
    return RobotSpheres(iiwa, IIWA14_SPHERES)


def q_horizontal():
    """Arm tipped by A2 = 90 deg: link 2 onwards lies along +x at z = 0.36 m."""
    q = torch.zeros(7, dtype=F64)
    q[1] = math.pi / 2
    return q


def test_arm_in_box_collides_while_the_hand_is_clear(spheres, iiwa):
    q = q_horizontal()
    ee = iiwa.ee_position(q)
    torch.testing.assert_close(ee, torch.tensor([0.946, 0.0, 0.36], dtype=F64), atol=1e-12, rtol=0)
    # a box around the elbow (x ~ 0.42 m), well away from the hand at x = 0.946 m
    box = Scene([Box((0.42, 0.0, 0.36 + 0.1), (0.1, 0.3, 0.1))], dim=3, safety_radius=0.02)
    traj = q.expand(1, 3, 7).clone()  # (N=1, T=3, D)
    assert bool(collision_free(iiwa.ee_position(traj), box.analytic_sdf)[0])  # hand only: clear
    assert not bool(robot_collision_free(traj, spheres, box.analytic_sdf)[0])  # arm: collides
    # the same pose next to a box moved far aside is clear
    far = Scene([Box((0.42, 0.6, 0.36), (0.1, 0.3, 0.1))], dim=3, safety_radius=0.02)
    assert bool(robot_collision_free(traj, spheres, far.analytic_sdf)[0])
    reward = RobotObstacleReward(spheres, far.analytic_sdf, safety_radius=0.02)
    torch.testing.assert_close(reward(traj), torch.zeros(1, 3, dtype=F64), atol=0, rtol=0)
    r_in = RobotObstacleReward(spheres, box.analytic_sdf, safety_radius=0.02)(traj)
    assert bool((r_in < 0).all())


def test_reward_against_hand_computation(iiwa):
    # two spheres: one on the flange (r = 0.05), one on link 4's origin (r = 0.1)
    sp = RobotSpheres(
        iiwa,
        [
            {"link": "iiwa_link_ee", "offset": [0, 0, 0], "radius": 0.05},
            {"link": "iiwa_link_4", "offset": [0, 0, 0], "radius": 0.1},
        ],
    )
    ob = Sphere((0.0, 0.0, 1.45), 0.1)  # above the straight-up arm (flange at z = 1.306)
    sdf = Scene([ob], dim=3, safety_radius=0.1).analytic_sdf
    eps, w = 0.1, 7.0
    q = torch.zeros(2, 1, 7, dtype=F64)
    q[1, 0, 1] = math.pi / 2  # second sample: arm horizontal, far from the obstacle
    r = RobotObstacleReward(sp, sdf, eps, w)(q)
    # sample 0: flange centre 0.144 m below the obstacle centre -> surface distance
    # 0.144 - 0.1 - 0.05 = -0.006; link 4 at z = 0.78: 0.67 - 0.2 = 0.47 > eps
    d_ee = (1.45 - 1.306) - 0.1 - 0.05
    want0 = -w * (eps - d_ee) / eps
    torch.testing.assert_close(r, torch.tensor([[want0], [0.0]], dtype=F64), atol=1e-12, rtol=0)
    clear = robot_clearance(q, sp, sdf)
    assert clear.shape == (2, 1, 2)
    torch.testing.assert_close(clear[0, 0, 0], torch.tensor(d_ee, dtype=F64), atol=1e-12, rtol=0)


def test_every_sphere_and_every_step_counts(spheres):
    # obstacle at the elbow of the horizontal pose only; a trajectory that passes that pose
    # at one single step is not collision-free
    box = Scene([Box((0.42, 0.0, 0.36), (0.05, 0.05, 0.05))], dim=3, safety_radius=0.02)
    q = torch.zeros(2, 5, 7, dtype=F64)  # straight up: clear of the box
    q[1, 3] = q_horizontal()
    free = robot_collision_free(q, spheres, box.analytic_sdf)
    assert free.tolist() == [True, False]
    r = RobotObstacleReward(spheres, box.analytic_sdf, 0.02)(q)
    assert r.shape == (2, 5)
    assert bool((r[0] == 0).all()) and bool((r[1, [0, 1, 2, 4]] == 0).all()) and r[1, 3] < 0
    # reward is the sum over spheres: equals the per-sphere computation
    clear = robot_clearance(q[1, 3], spheres, box.analytic_sdf)  # (P,)
    want = -100.0 * ((0.02 - clear).clamp(min=0) / 0.02).sum()
    torch.testing.assert_close(r[1, 3], want, atol=1e-9, rtol=0)


def test_margin_and_float32(spheres):
    box = Scene([Box((0.42, 0.0, 0.36 + 0.2), (0.1, 0.3, 0.1))], dim=3, safety_radius=0.02)
    q = q_horizontal().expand(1, 1, 7)
    clearance = float(robot_clearance(q, spheres, box.analytic_sdf).min())
    assert clearance > 0
    assert bool(robot_collision_free(q, spheres, box.analytic_sdf, margin=clearance - 1e-6)[0])
    assert not bool(robot_collision_free(q, spheres, box.analytic_sdf, margin=clearance + 1e-6)[0])
    r32 = RobotObstacleReward(spheres, box.analytic_sdf, 0.2)(q.float())
    r64 = RobotObstacleReward(spheres, box.analytic_sdf, 0.2)(q)
    assert r32.dtype == torch.float32
    torch.testing.assert_close(r32.double(), r64, atol=1e-3, rtol=1e-4)


@pytest.mark.parametrize("lead", [(), (5,), (4, 3), (2, 2, 3)])
def test_the_gradient_through_the_active_configurations_equals_the_full_one(spheres, lead):
    """`RobotObstacleReward` builds its graph through the configurations with a sphere in the
    margin only (the hinge is exactly zero elsewhere): rewards and gradients equal those of
    the whole graph (`_rewards`), for any leading shape, also with nothing active."""
    box = Scene([Box((0.42, 0.0, 0.46), (0.1, 0.3, 0.1))], dim=3, safety_radius=0.02)
    reward = RobotObstacleReward(spheres, box.analytic_sdf, safety_radius=0.03)
    g = torch.Generator().manual_seed(0)
    q0 = q_horizontal() + 0.3 * torch.randn(*lead, 7, generator=g, dtype=F64)
    for q in (q0, q0 + torch.tensor([2.0, 0, 0, 0, 0, 0, 0], dtype=F64)):  # some / none active
        a = q.clone().requires_grad_(True)
        b = q.clone().requires_grad_(True)
        ra, (rb, _) = reward(a), reward._rewards(b)
        assert ra.shape == tuple(lead)
        (ga,) = torch.autograd.grad(ra.sum(), a)
        (gb,) = torch.autograd.grad(rb.sum(), b)
        torch.testing.assert_close(ra, rb, atol=0, rtol=0)
        torch.testing.assert_close(ga, gb, atol=1e-12, rtol=0)
    with torch.no_grad():
        active = reward._rewards(q0)[1]
    assert bool(active.any()) and (lead == () or not bool(active.all()))  # the case bites


def test_self_collision_term(iiwa):
    sp = RobotSpheres(
        iiwa,
        [
            {"link": "iiwa_link_2", "offset": [0, 0, 0.1], "radius": 0.05},
            {"link": "iiwa_link_ee", "offset": [0, 0, 0], "radius": 0.05},
        ],
    )
    empty = Scene([], dim=3, safety_radius=0.1).analytic_sdf
    q = torch.zeros(1, 2, 7, dtype=F64)
    q[0, 1, 3], q[0, 1, 5] = 2.09, -2.09  # fold A4 and A6: the flange comes back to link 2
    reward = RobotObstacleReward(sp, empty, 0.1, self_collision_weight=3.0, self_margin=0.2)
    c = sp.centers(q)
    ds = (c[0, :, 0] - c[0, :, 1]).norm(dim=-1) - 0.1
    want = -3.0 * ((0.2 - ds).clamp(min=0) / 0.2)
    torch.testing.assert_close(reward(q)[0], want, atol=1e-12, rtol=0)
    assert float(want[0]) == 0.0 and float(want[1]) < 0
    pairs = sp.self_collision_pairs()
    assert pairs.tolist() == [[0, 1]]
    assert robot_collision_free(q, sp, empty, self_pairs=pairs).tolist() == [True]  # ds > 0
    tight = RobotSpheres(
        iiwa,
        [
            {"link": "iiwa_link_2", "offset": [0, 0, 0.1], "radius": 0.05},
            {"link": "iiwa_link_ee", "offset": [0, 0, 0], "radius": 0.2},
        ],
    )
    assert robot_collision_free(q, tight, empty, self_pairs=pairs).tolist() == [False]


def test_planar_reward_in_two_dimensions():
    arm = Planar2Link(1.0, 1.0)
    sp = RobotSpheres(arm, [{"link": "link1", "offset": [0.5, 0.0], "radius": 0.1}])
    sdf = Scene([Sphere((0.0, 0.5), 0.1)], dim=2, safety_radius=0.05).analytic_sdf
    q = torch.tensor([[[math.pi / 2, 0.0], [0.0, 0.0]]], dtype=F64)  # link 1 up / along x
    r = RobotObstacleReward(sp, sdf, 0.05, 1.0)(q)
    # up: sphere centre on the obstacle centre: d = -0.1 - 0.1 = -0.2 -> -(0.05 + 0.2) / 0.05
    torch.testing.assert_close(r, torch.tensor([[-5.0, 0.0]], dtype=F64), atol=1e-12, rtol=0)


def test_reward_errors(spheres):
    sdf = Scene([], dim=3, safety_radius=0.1).analytic_sdf
    with pytest.raises(UserInputError, match="safety_radius"):
        RobotObstacleReward(spheres, sdf, 0.0)
    with pytest.raises(UserInputError, match="RobotSpheres"):
        RobotObstacleReward("spheres", sdf, 0.1)
    with pytest.raises(UserInputError, match=r"\(N, T, D\)"):
        robot_collision_free(torch.zeros(7, dtype=F64), spheres, sdf)


# --------------------------------------------------------------------------- joint limits

LO = torch.tensor([-1.0, -2.0, -math.inf], dtype=F64)
HI = torch.tensor([1.0, 0.5, math.inf], dtype=F64)


def test_clip_keeps_samples_in_limits():
    g = torch.Generator().manual_seed(0)
    q = torch.randn(50, 7, 3, generator=g, dtype=F64) * 3
    c = clip_to_limits(q, LO, HI)
    assert bool(((c >= LO) & (c <= HI)).all())
    inside = (q >= LO) & (q <= HI)
    torch.testing.assert_close(c[inside], q[inside], atol=0, rtol=0)
    torch.testing.assert_close(c[..., 2], q[..., 2], atol=0, rtol=0)  # unlimited joint
    assert joint_limit_rate(c, LO, HI) == 1.0


def test_joint_limit_rate_counts_whole_trajectories():
    q = torch.zeros(4, 3, 3, dtype=F64)
    q[1, 2, 0] = 1.01  # one step of one joint over the upper limit
    q[3, 0, 1] = -2.5
    q[2, 1, 2] = 1e9  # the unlimited joint never counts
    assert within_limits(q, LO, HI).tolist() == [True, False, True, False]
    assert joint_limit_rate(q, LO, HI) == 0.5
    assert joint_limit_rate(q, LO, HI, atol=0.02) == 0.75


def test_joint_limit_reward_values():
    rew = JointLimitReward(LO, HI, margin=0.1, weight=10.0)
    q = torch.tensor([[[0.0, 0.0, 5.0], [0.95, -1.95, 0.0], [1.2, 0.5, 0.0]]], dtype=F64)
    # step 1: 0.05 into the band of joint 0 (upper) and 0.05 into joint 1's (lower)
    # step 2: joint 0 0.3 past (hi - margin), joint 1 exactly at its upper limit
    want = torch.tensor([[0.0, -10 * (0.5 + 0.5), -10 * (3.0 + 1.0)]], dtype=F64)
    torch.testing.assert_close(rew(q), want, atol=1e-12, rtol=0)
    with pytest.raises(UserInputError, match="margin"):
        JointLimitReward(LO, HI, margin=1.1)
    with pytest.raises(UserInputError, match=r"\(D,\)"):
        clip_to_limits(torch.zeros(2, 4, dtype=F64), LO, HI)
