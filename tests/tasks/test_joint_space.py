"""Joint space: exact normalisation of trajectories and TrajectoryGaussians, the joint-space
problem on the planar arm (IK of demos, reward = obstacle of the cut trajectory + limit
penalty, EE round trip), the iiwa's variance floor, IK errors naming the demo, the reverse
path (task-space result -> IK), and one short optimisation through `optimize`."""

import math

import pytest
import torch

from torch_demoopt.costs.joint_limits import clip_to_limits
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.optimize import OptimizerConfig, optimize
from torch_demoopt.robots import (
    IIWA14_SPHERES,
    IIWA14_URDF,
    KinematicChain,
    Planar2Link,
    RobotSpheres,
    fit_spheres,
)
from torch_demoopt.scene import Scene, Sphere
from torch_demoopt.tasks.joint_problem import (
    JointNormalization,
    build_joint_space_problem,
    task_result_to_joint,
)

F64 = torch.float64


def random_gaussian(T, D, seed):
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(T * D, T * D, generator=g, dtype=F64)
    return TrajectoryGaussian(
        torch.randn(T, D, generator=g, dtype=F64), a @ a.T + 0.1 * torch.eye(T * D, dtype=F64)
    )


def test_normalisation_of_gaussians_is_exact():
    T, D = 4, 3
    g = random_gaussian(T, D, 0)
    norm = JointNormalization(
        torch.tensor([0.5, 2.0, 0.1], dtype=F64), torch.tensor([1.0, -0.3, 0.2], dtype=F64)
    )
    u = norm.gaussian_to_normalized(g)
    # independent computation: u = A^-1 (q - o) with A = I_T (x) diag(scale)
    A = torch.kron(torch.eye(T, dtype=F64), torch.diag(norm.scale))
    Ai = torch.linalg.inv(A)
    torch.testing.assert_close(u.covariance, Ai @ g.covariance @ Ai.T, atol=1e-12, rtol=1e-12)
    torch.testing.assert_close(
        u.flat_mean, Ai @ (g.flat_mean - norm.offset.repeat(T)), atol=1e-12, rtol=0
    )
    back = norm.gaussian_to_joint(u)
    torch.testing.assert_close(back.mean, g.mean, atol=1e-14, rtol=0)
    torch.testing.assert_close(back.covariance, g.covariance, atol=1e-12, rtol=1e-14)
    # trajectories map the same way as the Gaussian's mean; KL is invariant
    x = torch.randn(5, T, D, dtype=F64, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(norm.to_joint(norm.to_normalized(x)), x, atol=1e-14, rtol=0)
    h = random_gaussian(T, D, 2)
    torch.testing.assert_close(u.kl(norm.gaussian_to_normalized(h)), g.kl(h), atol=1e-8, rtol=1e-10)


def test_normalisation_constructors():
    lo = torch.tensor([-2.0, 0.0, -math.inf], dtype=F64)
    hi = torch.tensor([2.0, 1.0, math.inf], dtype=F64)
    n = JointNormalization.from_limits(lo, hi)
    ul, uh = n.limits_normalized(lo, hi)
    torch.testing.assert_close(ul, torch.tensor([-1.0, -1.0, -math.inf], dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(uh, torch.tensor([1.0, 1.0, math.inf], dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(
        n.to_normalized(torch.tensor([0.0, 0.75, 3.0], dtype=F64)),
        torch.tensor([0.0, 0.5, 3.0], dtype=F64),
        atol=1e-15,
        rtol=0,
    )
    q = torch.zeros(2, 3, 2, dtype=F64)
    q[1, :, 0] = 1.0  # joint 0 moves (std 0.5), joint 1 does not
    d = JointNormalization.from_demos(q, min_scale=0.05)
    torch.testing.assert_close(d.scale, torch.tensor([0.5, 0.05], dtype=F64), atol=1e-15, rtol=0)
    torch.testing.assert_close(d.offset, torch.tensor([0.5, 0.0], dtype=F64), atol=1e-15, rtol=0)
    with pytest.raises(UserInputError, match="scale"):
        JointNormalization(torch.tensor([1.0, 0.0]), torch.zeros(2))


# --------------------------------------------------------------------------- planar problem


def letter_demos(K=5, T=15, seed=0):
    """An arc of radius ~1.2 m in front of a 1 + 0.8 m arm, K noisy copies (K, T, 2)."""
    g = torch.Generator().manual_seed(seed)
    s = torch.linspace(0, 1, T, dtype=F64)
    a = -0.5 + 1.0 * s
    base = torch.stack([1.2 * torch.cos(a), 1.2 * torch.sin(a) + 0.1 * torch.sin(math.pi * s)], -1)
    return (
        base[None]
        + 0.02 * torch.randn(K, 1, 2, generator=g, dtype=F64)
        + 0.005 * torch.randn(K, T, 2, generator=g, dtype=F64)
    )


@pytest.fixture(scope="module")
def planar_problem():
    arm = Planar2Link(1.0, 0.8)
    spheres = RobotSpheres(arm, fit_spheres(arm, 0.05))
    scene = Scene([Sphere((1.2, 0.05), 0.1)], dim=2, safety_radius=0.05)
    demos = letter_demos()
    return build_joint_space_problem(arm, demos, spheres, scene.analytic_sdf, 0.05), scene


def test_planar_problem_pieces(planar_problem):
    prob, scene = planar_problem
    K, T, D = prob.demos_joint.shape
    assert (K, T, D) == (5, 15, 2)
    assert prob.ik.max_residual < 1e-10
    # d in normalised units maps back onto the sample mean of the IK'd demos
    torch.testing.assert_close(
        prob.demo_dist_joint.mean, prob.demos_joint.mean(0), atol=1e-12, rtol=0
    )
    u_demos = prob.normalization.to_normalized(prob.demos_joint)
    torch.testing.assert_close(prob.to_task_space(u_demos), prob.demos_task, atol=1e-10, rtol=0)
    # reward = obstacle reward of the cut joint trajectory + limit penalty of the uncut one
    g = torch.Generator().manual_seed(0)
    u = prob.demo_dist.sample(20, g) * 30  # large excursions leave the limits
    q = prob.normalization.to_joint(u)
    assert not bool(((q >= prob.lower) & (q <= prob.upper)).all())
    want = prob.obstacle_reward(clip_to_limits(q, prob.lower, prob.upper)) + prob.limit_reward(q)
    torch.testing.assert_close(prob.reward_fn(u), want, atol=1e-12, rtol=0)
    uc = prob.project(u)
    qc = prob.normalization.to_joint(uc)
    assert bool(((qc >= prob.lower - 1e-12) & (qc <= prob.upper + 1e-12)).all())
    # the obstacle sits on the demos: the demo mean collides
    r_mean = prob.reward_fn(prob.demo_dist.mean[None])
    assert r_mean.shape == (1, 15) and float(r_mean.min()) < 0


def test_optimisation_through_the_problem(planar_problem):
    prob, _ = planar_problem
    g = torch.Generator().manual_seed(0)
    before = prob.evaluate(prob.demo_dist, 500, g)
    res = optimize(
        prob.demo_dist,
        prob.reward_fn,
        OptimizerConfig(policy="gaussian", B=1.0, iterations=30, samples=100, tol=0.0),
        generator=g,
    )
    after = prob.evaluate(res.final, 500, g)
    assert before["collision_free_rate"] < 0.2
    assert after["collision_free_rate"] > 0.9
    assert after["joint_limit_rate"] == 1.0
    assert after["ee_mean"].shape == (15, 2)
    qd = prob.joint_distribution(res.final)
    torch.testing.assert_close(
        qd.mean, prob.normalization.to_joint(res.final.mean), atol=1e-14, rtol=0
    )


def test_base_pose_moves_the_robot_not_the_world(planar_problem):
    prob, scene = planar_problem
    yaw, t = 0.7, torch.tensor([3.0, -2.0], dtype=F64)
    c, s = math.cos(yaw), math.sin(yaw)
    T_world_base = torch.tensor([[c, -s, 3.0], [s, c, -2.0], [0, 0, 1]], dtype=F64)
    R = T_world_base[:2, :2]
    demos_w = prob.demos_task @ R.T + t  # the same demos, seen from a moved robot
    ob_w = Scene(
        [Sphere(tuple((R @ torch.tensor([1.2, 0.05], dtype=F64) + t).tolist()), 0.1)],
        dim=2,
        safety_radius=0.05,
    )
    moved = build_joint_space_problem(
        prob.robot, demos_w, prob.spheres, ob_w.analytic_sdf, 0.05, base=T_world_base
    )
    torch.testing.assert_close(moved.demos_joint, prob.demos_joint, atol=1e-10, rtol=0)
    u = prob.demo_dist.sample(10, torch.Generator().manual_seed(0))
    torch.testing.assert_close(moved.reward_fn(u), prob.reward_fn(u), atol=1e-9, rtol=0)
    torch.testing.assert_close(
        moved.to_task_space(u), prob.to_task_space(u) @ R.T + t, atol=1e-12, rtol=0
    )
    torch.testing.assert_close(
        moved.sphere_centers(u), prob.sphere_centers(u) @ R.T + t, atol=1e-12, rtol=0
    )
    with pytest.raises(UserInputError, match="base"):
        build_joint_space_problem(
            prob.robot,
            demos_w,
            prob.spheres,
            ob_w.analytic_sdf,
            0.05,
            base=torch.zeros(4, dtype=F64),
        )


def test_unreachable_demo_names_the_point():
    arm = Planar2Link(1.0, 0.8)
    spheres = RobotSpheres(arm, fit_spheres(arm, 0.05))
    demos = letter_demos()
    demos[3, 7] = torch.tensor([3.0, 0.0], dtype=F64)
    sdf = Scene([], dim=2, safety_radius=0.05).analytic_sdf
    with pytest.raises(UserInputError, match=r"demo 3, step 7"):
        build_joint_space_problem(arm, demos, spheres, sdf, 0.05)
    other = Planar2Link(1.0, 0.8)
    with pytest.raises(UserInputError, match="same robot"):
        build_joint_space_problem(other, letter_demos(), spheres, sdf, 0.05)
    with pytest.raises(UserInputError, match="normalization"):
        build_joint_space_problem(arm, letter_demos(), spheres, sdf, 0.05, normalization="x")


def test_iiwa_problem_has_a_positive_definite_demo_distribution():
    chain = KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")
    spheres = RobotSpheres(chain, IIWA14_SPHERES)
    g = torch.Generator().manual_seed(0)
    T = 6
    s = torch.linspace(0, 1, T, dtype=F64)
    path = torch.stack([0.55 + 0 * s, -0.3 + 0.6 * s, 0.3 + 0.2 * torch.sin(math.pi * s)], -1)
    demos = path[None] + 0.02 * torch.randn(4, 1, 3, generator=g, dtype=F64)
    sdf = Scene([], dim=3, safety_radius=0.05).analytic_sdf
    q0 = torch.tensor([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], dtype=F64)
    prob = build_joint_space_problem(chain, demos, spheres, sdf, 0.05, q0=q0, min_joint_std=0.01)
    assert prob.ik.max_residual < 1e-6
    # A7 does not move the flange position: position-only IK leaves it at q0 in every demo
    assert float(prob.demos_joint[..., 6].std()) < 1e-12
    var_rad = prob.demo_dist_joint.variance.mean(0)  # (D,) [rad^2]
    assert bool((var_rad >= 0.01**2 * (1 - 1e-9)).all())
    torch.linalg.cholesky(prob.demo_dist.covariance)  # positive definite
    r = prob.reward_fn(prob.demo_dist.sample(8, g))
    assert r.shape == (8, T) and bool((r <= 0).all())


def test_reverse_path_ik_of_a_task_space_result():
    arm = Planar2Link(1.0, 0.8)
    demos = letter_demos()
    flat = demos.reshape(5, -1)
    cov = torch.cov(flat.T) + 1e-6 * torch.eye(flat.shape[1], dtype=F64)
    dist = TrajectoryGaussian(demos.mean(0), cov)
    g = torch.Generator().manual_seed(0)
    out = task_result_to_joint(arm, dist, n_samples=20, generator=g)
    assert out.samples.q.shape == (20, 15, 2) and out.mean.q.shape == (1, 15, 2)
    torch.testing.assert_close(arm.fk(out.samples.q), out.positions, atol=1e-10, rtol=0)
    assert out.ik_max_error < 1e-10 and out.reachable_rate() == 1.0
