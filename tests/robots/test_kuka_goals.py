"""The end effector reaches its goals in joint space: the goal term of the joint-space reward
(costs/robot_obstacle.py `EndEffectorGoalReward`), its construction from the demos
(tasks/joint.py `demo_goal_reward`) and the re-optimisation of a conditioned ProMP
(tasks/joint_promp.py `refine_conditioned`)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch

from torch_demoopt.config.schema import RobotConfig
from torch_demoopt.costs.robot_obstacle import EndEffectorGoalReward
from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import Planar2Link
from torch_demoopt.tasks.joint import demo_goal_reward
from torch_demoopt.tasks.robot_setup import end_effector_world

F64 = torch.float64


def _first_two(q):  # a linear "forward kinematics": the end effector is (q_0, q_1)
    return q[..., :2]


def _reward(**kw):
    mean = torch.tensor([[1.0, 2.0], [0.0, 0.0]], dtype=F64)
    cov = torch.stack([torch.diag(torch.tensor([4.0, 0.25], dtype=F64)), torch.eye(2, dtype=F64)])
    args = dict(threshold=1.0, weight=10.0)
    args.update(kw)
    return EndEffectorGoalReward(_first_two, [0, -1], mean, cov, 5, **args)


def test_goal_reward_is_the_hinge_on_the_mahalanobis_distance():
    r = _reward()
    q = torch.zeros(3, 5, 3, dtype=F64)
    q[0, 0, :2] = torch.tensor([1.0 + 2.0 * 3.0, 2.0])  # 3 std along x at step 0
    q[1, 0, :2] = torch.tensor([1.0, 2.0 + 0.5 * 0.5])  # 0.5 std along y: inside
    q[2, 0, :2] = torch.tensor([1.0 + 2.0 * 3.0, 2.0 + 0.5 * 4.0])  # (3, 4) std: 5
    q[:, -1, :2] = torch.tensor([[0.0, 0.0], [2.0, 0.0], [0.0, -1.5]])  # 0, 2, 1.5 std
    out = r(q)
    expected = torch.zeros(3, 5, dtype=F64)
    expected[:, 0] = -10.0 * torch.tensor([3.0 - 1.0, 0.0, 5.0 - 1.0], dtype=F64)
    expected[:, -1] = -10.0 * torch.tensor([0.0, 2.0 - 1.0, 1.5 - 1.0], dtype=F64)
    torch.testing.assert_close(out, expected, atol=1e-12, rtol=0)
    torch.testing.assert_close(
        r.distance(q),
        torch.tensor([[3.0, 0.0], [0.5, 2.0], [5.0, 1.5]], dtype=F64),
        atol=1e-12,
        rtol=0,
    )


def test_goal_reward_uses_the_full_covariance():
    # correlated covariance: delta^2 = e^T C^-1 e, checked against an explicit inverse
    A = torch.tensor([[1.0, 0.3], [0.0, 0.5]], dtype=F64)
    C = A @ A.T + 0.1 * torch.eye(2, dtype=F64)
    m = torch.tensor([0.2, -0.1], dtype=F64)
    r = EndEffectorGoalReward(_first_two, [2], m[None], C[None], 3, threshold=0.0, weight=1.0)
    q = torch.randn(7, 3, 2, generator=torch.Generator().manual_seed(0), dtype=F64)
    e = q[:, 2] - m
    delta = (e @ torch.linalg.inv(C) * e).sum(-1).sqrt()
    torch.testing.assert_close(r.distance(q)[:, 0], delta, atol=1e-12, rtol=0)
    torch.testing.assert_close(r(q)[:, 2], -delta, atol=1e-12, rtol=0)
    torch.testing.assert_close(r(q)[:, :2], torch.zeros(7, 2, dtype=F64), atol=0, rtol=0)


def test_goal_reward_float32_follows_the_input():
    r = _reward()
    q = torch.ones(2, 5, 3, dtype=torch.float32)
    out = r(q)
    assert out.dtype == torch.float32 and out.shape == (2, 5)
    torch.testing.assert_close(out.double(), r(q.double()), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    "kw, expect",
    [
        (dict(steps=[5]), "time steps in"),
        (dict(steps=[1, -4]), "same time step twice"),
        (dict(cov=-torch.eye(2, dtype=F64)[None].repeat(2, 1, 1)), "positive definite"),
        (dict(weight=-1.0), "weight"),
        (dict(mean=torch.zeros(3, 2, dtype=F64)), "mean must be (2, dim)"),
    ],
    ids=["step_out_of_range", "duplicate_step", "bad_cov", "negative_weight", "bad_mean"],
)
def test_goal_reward_bad_input(kw, expect):
    args = dict(
        ee_fn=_first_two,
        steps=[0, -1],
        mean=torch.zeros(2, 2, dtype=F64),
        cov=torch.eye(2, dtype=F64)[None].repeat(2, 1, 1),
        horizon=5,
    )
    args.update(kw)
    with pytest.raises(UserInputError, match=expect.replace("(", r"\(").replace(")", r"\)")):
        EndEffectorGoalReward(**args)


def test_goal_reward_needs_whole_trajectories():
    with pytest.raises(UserInputError, match="whole trajectories of T = 5"):
        _reward()(torch.zeros(4, 3, 3, dtype=F64))  # a window of 3 steps


# ------------------------------------------------------------------ built from the demos


def _cfg(**robot):
    rc = RobotConfig(**{"goal_weight": 50.0, "goal_threshold": 2.0, **robot})
    return SimpleNamespace(robot=rc, window=SimpleNamespace(coupled=True))


def _setup():
    arm = Planar2Link(1.0, 1.0)
    base = SimpleNamespace(to_world=lambda p: p + torch.tensor([0.5, -0.25], dtype=p.dtype))
    return SimpleNamespace(robot=arm, base=base, dim=2)


def test_demo_goal_region_is_the_demos_spread_plus_the_floor():
    g = torch.Generator().manual_seed(1)
    demos = torch.randn(6, 4, 2, generator=g, dtype=F64)
    setup = _setup()
    r = demo_goal_reward(_cfg(goal_min_std=0.1), demos, setup)
    assert r.steps.tolist() == [0, 3] and r.weight == 50.0 and r.threshold == 2.0
    for i, t in enumerate((0, 3)):
        x = demos[:, t]
        torch.testing.assert_close(r.mean[i], x.mean(0), atol=1e-12, rtol=0)
        cov = torch.cov(x.T) + 0.01 * torch.eye(2, dtype=F64)
        torch.testing.assert_close(r.chol[i] @ r.chol[i].T, cov, atol=1e-12, rtol=0)
    # the end effector is the arm's tip in the world frame
    q = torch.tensor([[[0.3, -0.4]] * 4], dtype=F64)
    tip = end_effector_world(setup, q[0, 0])
    expected = torch.tensor([math.cos(0.3) + math.cos(-0.1), math.sin(0.3) + math.sin(-0.1)])
    torch.testing.assert_close(tip, expected.to(F64) + torch.tensor([0.5, -0.25], dtype=F64))
    e = tip - r.mean[1]
    cov = torch.cov(demos[:, 3].T) + 0.01 * torch.eye(2, dtype=F64)
    delta = (e @ torch.linalg.inv(cov) @ e).sqrt()
    torch.testing.assert_close(r.distance(q)[0, 1], delta, atol=1e-10, rtol=0)


def test_one_demo_gets_the_floor_only_and_weight_zero_is_off():
    demos = torch.zeros(1, 3, 2, dtype=F64)
    r = demo_goal_reward(_cfg(goal_min_std=0.2, goal_steps=[-1]), demos, _setup())
    torch.testing.assert_close(
        r.chol[0] @ r.chol[0].T, 0.04 * torch.eye(2, dtype=F64), atol=1e-12, rtol=0
    )
    assert demo_goal_reward(_cfg(goal_weight=0.0), demos, _setup()) is None


@pytest.mark.parametrize(
    "robot, coupled, expect",
    [
        (dict(goal_steps=[7]), True, "robot.goal_steps"),
        (dict(goal_steps=[]), True, "non-empty"),
        (dict(goal_min_std=0.0), True, "robot.goal_min_std"),
        (dict(goal_threshold=-1.0), True, "robot.goal_threshold"),
        (dict(), False, "window.coupled=false"),
    ],
    ids=["step", "no_steps", "floor", "threshold", "independent_windows"],
)
def test_demo_goal_bad_settings(robot, coupled, expect):
    cfg = _cfg(**robot)
    cfg.window.coupled = coupled
    with pytest.raises(UserInputError, match=expect):
        demo_goal_reward(cfg, torch.zeros(3, 4, 2, dtype=F64), _setup())


# ------------------------------------------------------------------ refined conditioning


def _compose(overrides):
    from pathlib import Path

    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    from torch_demoopt.config import register_configs
    from torch_demoopt.config.schema import check_choices

    register_configs()
    conf_dir = str(Path(__file__).resolve().parents[2] / "conf")
    with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
        cfg = OmegaConf.to_object(hydra_compose("config", overrides=overrides))
    check_choices(cfg)
    return cfg


@pytest.mark.slow
def test_refining_the_conditioned_promp_clears_the_arm_and_keeps_both_ends():
    """The demos' ProMP conditioned on box 4 runs the arm into setting B's wall;
    `refine_conditioned` (at most 30 iterations, ended by the first iterate whose samples
    clear the arm: `clears_the_arm`) gets it clear and keeps the hand on the box at the end
    and on the grasp at the start (issue 15)."""
    from torch_demoopt.costs.joint_limits import clip_to_limits
    from torch_demoopt.costs.robot_obstacle import robot_collision_free
    from torch_demoopt.promp.pipeline import promp_from_distribution, trajectory_gaussian
    from torch_demoopt.tasks import build_joint_task, build_problem
    from torch_demoopt.tasks.joint_promp import (
        clears_the_arm,
        condition_on_end_effector,
        held_start,
        refine_conditioned,
    )

    cfg = _compose(["scene=pick_place_b", "robot=kuka_iiwa14", "space=joint"])
    jt = build_joint_task(cfg, build_problem(cfg))
    prob = jt.joint
    goal = jt.goals[3]  # box 4, never demonstrated
    demos = promp_from_distribution(prob.demo_dist_joint, cfg.promp)
    grasp = held_start(cfg, jt)  # the kuka's goal_steps hold step 0: the demos' mean start
    assert grasp is not None
    std = cfg.promp.observation_std
    conditioned = condition_on_end_effector(demos, jt.setup, goal, std)
    conditioned = condition_on_end_effector(conditioned, jt.setup, grasp, std, phase=0.0)
    refined, result = refine_conditioned(
        cfg, jt, conditioned, goal, torch.Generator().manual_seed(0), start=grasp
    )
    assert 1 <= result.iterations <= cfg.robot.refine_iterations == 30  # a cap
    assert result.status == "stopped"  # by the check, before the cap
    assert clears_the_arm(prob, result.final, cfg.seed)
    sdf = prob.base.sdf_in_base(prob.sdf)
    T = prob.demo_dist.T  # noqa: N806

    def clear_and_end(promp):
        g = torch.Generator().manual_seed(1)
        q = trajectory_gaussian(promp, T).sample(300, g)  # (n, T, D) [rad]
        q = clip_to_limits(q, prob.lower, prob.upper)
        free = robot_collision_free(q, prob.spheres, sdf).double().mean()
        ends = end_effector_world(jt.setup, q.mean(0)[[0, -1]])  # the mean's ends
        return float(free), float((ends[1] - goal).norm()), float((ends[0] - grasp).norm())

    free_before, _, _ = clear_and_end(conditioned)
    free_after, err_after, start_after = clear_and_end(refined)
    assert free_before < 0.1  # the conditioning alone goes through the wall (0.00)
    assert free_after > 0.9  # 0.99 of the check's own 500 samples
    assert err_after < 0.01  # [m]: still at the box
    assert start_after < 0.01  # [m]: and still at the grasp
