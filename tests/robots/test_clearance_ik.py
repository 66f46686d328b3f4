"""Whole-arm-aware IK (`robots.ik.ClearanceIK`, issue 15): a posture whose forearm lies in an
obstacle is replaced by one on a clear branch that still reaches the same point; the sweep
keeps every demo on one continuous branch; a point no posture clears is reported through
the clearance, and orientation targets are refused."""

import pytest
import torch

from torch_demoopt.costs.robot_obstacle import robot_clearance
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import (
    IIWA14_SPHERES,
    IIWA14_URDF,
    ClearanceIK,
    KinematicChain,
    RobotSpheres,
    clearance_posture,
    clearance_postures,
    ik_trajectories,
)

F64 = torch.float64
Q0 = torch.tensor([0.0, 0.9, 0.0, -1.0, 0.0, 1.2, 0.0], dtype=F64)


@pytest.fixture(scope="module")
def arm():
    chain = KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")
    return chain, RobotSpheres(chain, IIWA14_SPHERES)


def ball_sdf(center, radius):
    def sdf(x):
        return (x - center.to(x)).norm(dim=-1) - radius

    return sdf


def elbow_blocked(arm):
    """A target, the plain IK posture reaching it, and a ball on that posture's elbow."""
    chain, spheres = arm
    target = chain.ee_position(Q0[None])[0]
    plain = ik_trajectories(chain, target[None, None], q0=Q0).q[0, 0]
    centers = spheres.centers(plain[None])[0]  # (P, 3)
    elbow = centers[spheres.sphere_links.index("iiwa_link_4")]  # swings about shoulder-wrist
    return target, plain, ball_sdf(elbow, 0.04)


def test_the_plain_posture_collides_and_the_clearance_search_finds_a_free_branch(arm):
    chain, spheres = arm
    target, plain, sdf = elbow_blocked(arm)
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), goal=0.06)
    assert float(robot_clearance(plain[None], spheres, sdf).min()) < 0  # the setup bites
    q, clear, res, best = clearance_posture(
        chain, target, plain, how, torch.Generator().manual_seed(0)
    )
    assert float(best) >= float(clear)
    assert float(res) < 1e-6  # the hand is still on its target
    assert float(robot_clearance(q[None], spheres, sdf).min()) == pytest.approx(float(clear))
    assert float(clear) > 0.02  # the whole arm is clear by a margin
    lo, hi = chain.limits
    assert bool(((q >= lo) & (q <= hi)).all())


def test_the_sweep_keeps_the_arm_clear_and_continuous_on_one_branch(arm):
    chain, spheres = arm
    target, plain, sdf = elbow_blocked(arm)
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), goal=0.06)
    s = torch.linspace(0, 1, 10, dtype=F64)[:, None]
    path = target + s * torch.tensor([0.0, 0.1, 0.05], dtype=F64)  # (T, 3), 11 cm long
    demos = path[None] + torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0]], dtype=F64)[:, None]
    out = ik_trajectories(chain, demos, q0=Q0, clearance=how)
    plain_out = ik_trajectories(chain, demos, q0=Q0)
    assert out.max_residual < 1e-6
    assert float(robot_clearance(plain_out.q, spheres, sdf).amin()) < 0  # plain IK collides
    assert out.clearance.shape == (2, 10)
    assert float(out.clearance.min()) > 0
    torch.testing.assert_close(
        out.clearance, robot_clearance(out.q, spheres, sdf).amin(-1), atol=1e-12, rtol=0
    )
    # one branch: no joint jumps between neighbouring steps, and both demos start together
    assert float(out.q.diff(dim=1).abs().max()) < 0.3
    assert float((out.q[0, 0] - out.q[1, 0]).abs().max()) < 0.1


def test_a_point_inside_the_obstacle_has_no_clear_posture(arm):
    chain, spheres = arm
    target = chain.ee_position(Q0[None])[0]
    sdf = ball_sdf(target, 0.05)  # the hand itself would be in the ball
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), goal=0.06, starts=32)
    _, clear, res, best = clearance_posture(chain, target, Q0, how)
    assert float(res) < 1e-6 and float(clear) <= float(best) < 0


def test_clearance_ik_refuses_an_orientation_target(arm):
    chain, spheres = arm
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, ball_sdf(torch.zeros(3), 0.1)))
    p = chain.ee_position(Q0[None])[None]  # (1, 1, 3)
    with pytest.raises(UserInputError, match="orientation"):
        ik_trajectories(chain, p, q0=Q0, orientation=torch.eye(3, dtype=F64), clearance=how)


def test_max_jump_keeps_the_goal_posture_on_the_seeds_branch(arm):
    """`max_jump` (the ProMP stage's guard against far branches): only postures that near the
    seed compete, besides the seed's own (descended) posture; reachability still looks at
    every posture searched."""
    chain, spheres = arm
    target, plain, sdf = elbow_blocked(arm)
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), goal=0.06, starts=64)

    def search(max_jump):
        g = torch.Generator().manual_seed(0)
        return clearance_posture(chain, target, plain, how, g, max_jump=max_jump)

    free, clear_free, _, best_free = search(None)
    own, _, res, best = search(1e-9)  # nothing but the seed's own posture
    near, _, _, _ = search(2.0)
    assert float(res) < 1e-6
    assert float(best) == float(best_free) >= float(clear_free) > 0
    assert float((near - plain).norm()) <= 2.0 or torch.equal(near, own)
    assert float((own - plain).norm()) < 0.5  # the seed's own posture stays on its branch


def test_one_batched_search_finds_each_targets_posture_as_its_own_search_does(arm):
    """`clearance_postures` (the ProMP stage's goals in one batch) against one
    `clearance_posture` per target: the batch runs its descent until every target's has
    settled, so the postures agree up to that last polish, not bit for bit."""
    chain, spheres = arm
    target, plain, sdf = elbow_blocked(arm)
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), goal=0.06, starts=64)
    targets = torch.stack([target, target + torch.tensor([0.0, 0.05, -0.03], dtype=F64)])
    q, clear, res, best = clearance_postures(
        chain, targets, plain, how, torch.Generator().manual_seed(0)
    )
    assert q.shape == (2, 7) and clear.shape == res.shape == best.shape == (2,)
    assert float(res.max()) < 1e-6  # every hand on its own target
    torch.testing.assert_close(clear, robot_clearance(q, spheres, sdf).amin(-1), atol=1e-12, rtol=0)
    for i in range(2):
        qi, ci, _, bi = clearance_posture(
            chain, targets[i], plain, how, torch.Generator().manual_seed(0)
        )
        assert float((q[i] - qi).abs().max()) < 0.05
        assert float(clear[i]) == pytest.approx(float(ci), abs=2e-3)
        assert float(best[i]) >= float(clear[i]) > 0.02
        assert float(best[i]) == pytest.approx(float(bi), abs=2e-3)


def test_no_targets_and_bad_narrowing(arm):
    chain, spheres = arm
    target, plain, sdf = elbow_blocked(arm)
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), starts=8)
    q, clear, res, best = clearance_postures(chain, target[:0].reshape(0, 3), plain, how)
    assert q.shape == (0, 7) and clear.numel() == res.numel() == best.numel() == 0
    with pytest.raises(UserInputError, match="keep=0"):
        clearance_postures(chain, target[None], plain, ClearanceIK(how.clearance, keep=0))


def test_a_seed_that_misses_the_target_gives_way_to_the_nearest_solution(arm):
    """max_jump protects the seed's branch; a seed that does not itself reach the target
    earns no exemption from it: within the jump only solved postures compete, and with none
    there the one nearest the seed is returned."""
    chain, spheres = arm
    target, plain, sdf = elbow_blocked(arm)
    how = ClearanceIK(lambda q: robot_clearance(q, spheres, sdf), goal=0.06, starts=32)
    lo, hi = chain.limits
    seed = lo.to(F64) * 0.98  # every joint near its lower limit: far from any solution
    g = torch.Generator().manual_seed(0)
    q, _, res, _ = clearance_posture(chain, target, seed, how, g, max_iters=3, max_jump=0.5)
    assert float(res) < 1e-6  # a posture that reaches the target, not the failed seed
    free, _, _, _ = clearance_posture(
        chain, target, seed, how, torch.Generator().manual_seed(0), max_iters=3
    )
    # with nothing within 0.5 rad, the nearest solution, not the clearest
    assert float((q - seed).norm()) <= float((free - seed).norm()) + 1e-9
