"""Joint-space metrics (metrics.py): ``variance_ratio_distant`` and
``ee_variance_ratio_distant`` of `joint_metrics` and ``jerk_ratio`` of
`joint_conditioned_metrics`, on the planar 2-link arm, against computations from the same
random stream."""

import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.costs.joint_limits import clip_to_limits
from torch_demoopt.costs.robot_obstacle import robot_clearance
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.metrics import (
    JOINT_CONDITIONED_KEYS,
    JOINT_METRIC_KEYS,
    METRIC_KEYS,
    joint_conditioned_metrics,
    joint_metrics,
)
from torch_demoopt.robots import Planar2Link, RobotSpheres, fit_spheres
from torch_demoopt.scene import Scene, Sphere
from torch_demoopt.tasks.joint_problem import build_joint_space_problem

F64 = torch.float64
K, T = 5, 15


def arc_demos():
    """An arc of radius 1.2 m in front of a 1 + 0.8 m arm, K noisy copies (K, T, 2) [m]."""
    g = torch.Generator().manual_seed(0)
    s = torch.linspace(0, 1, T, dtype=F64)
    a = -0.5 + 1.0 * s
    base = torch.stack([1.2 * torch.cos(a), 1.2 * torch.sin(a) + 0.1 * torch.sin(math.pi * s)], -1)
    return (
        base[None]
        + 0.02 * torch.randn(K, 1, 2, generator=g, dtype=F64)
        + 0.005 * torch.randn(K, T, 2, generator=g, dtype=F64)
    )


@pytest.fixture(scope="module")
def planar():
    arm = Planar2Link(1.0, 0.8)
    spheres = RobotSpheres(arm, fit_spheres(arm, 0.05))
    scene = Scene([Sphere((1.2, 0.05), 0.1)], dim=2, safety_radius=0.05)
    prob = build_joint_space_problem(arm, arc_demos(), spheres, scene.analytic_sdf, 0.05)
    task_demos = fit_trajectory_gaussian(prob.demos_task)
    d = prob.demo_dist
    # a result: the demos' distribution (normalised) with a time-varying variance scale
    scale = torch.linspace(0.5, 2.0, T, dtype=F64).repeat_interleave(prob.D).sqrt()
    final = TrajectoryGaussian(d.mean, scale[:, None] * d.covariance * scale[None, :])
    result = SimpleNamespace(
        initial=d,
        demos=d,
        seconds=0.1,
        iterations=1,
        status="converged",
        merge=SimpleNamespace(repaired=False),
    )
    return prob, scene, task_demos, final, result


def test_ee_variance_ratio_distant_against_the_same_samples(planar):
    prob, scene, task_demos, final, result = planar
    n = 300
    m = joint_metrics(prob, final, result, task_demos, 2, torch.Generator().manual_seed(4), n)
    assert tuple(m) == JOINT_METRIC_KEYS
    # independent: the end effector of the same samples (q's are drawn first), its sample
    # variance over d_x's, on the steps where d_x's mean clears the obstacle by a quarter
    # of the task demos' bounding-box diagonal
    u = final.sample(n, torch.Generator().manual_seed(4))
    ee = prob.to_task_space(u)  # (n, T, 2), cut at the limits
    pts = prob.demos_task.reshape(-1, 2)
    extent = math.hypot(*(pts.max(0).values - pts.min(0).values).tolist())
    centre = torch.tensor([1.2, 0.05], dtype=F64)
    clearance = (task_demos.mean - centre).norm(dim=-1) - 0.1  # analytic distance to the disc
    distant = clearance > 0.25 * extent
    assert 0 < int(distant.sum()) < T  # the obstacle sits on the arc: some steps are near
    ratio = ee.var(0) / task_demos.variance  # (T, 2)
    assert_close(m["ee_variance_ratio_distant"], float(ratio[distant].mean()), rtol=1e-9, atol=0)
    assert not any("ee_variance_ratio_distant" in n for n in m["warnings"] + m["notes"])

    # joint space: per joint, on the steps where every sphere of the arm at the demos' mean
    # configuration clears the obstacle by a quarter of the same extent
    d_joint = prob.demo_dist_joint
    q_mean = clip_to_limits(d_joint.mean, prob.lower, prob.upper)
    arm = robot_clearance(q_mean, prob.spheres, prob.base.sdf_in_base(scene.analytic_sdf))
    arm_distant = arm.amin(-1) > 0.25 * extent  # (T,)
    assert 0 < int(arm_distant.sum()) < T
    var_q = prob.joint_distribution(final).variance
    want = (var_q / d_joint.variance)[arm_distant].mean()
    assert_close(m["variance_ratio_distant"], float(want), rtol=1e-12, atol=0)
    # the time-varying scale 0.5 .. 2 of the covariance is what the ratio sees, per step
    t = torch.arange(T)[arm_distant].to(F64)
    assert_close(
        m["variance_ratio_distant"], float((0.5 + 1.5 * t / (T - 1)).mean()), rtol=1e-9, atol=0
    )


def test_joint_metrics_keep_the_task_space_columns():
    """Sweeps mix task- and joint-space runs: every task key is a joint key, in order."""
    assert tuple(k for k in JOINT_METRIC_KEYS if k in METRIC_KEYS) == METRIC_KEYS


def test_ee_variance_ratio_distant_null_with_a_warning(planar):
    prob, _, task_demos, final, result = planar

    def hugging(p):  # an obstacle surface 1 cm from every point
        return torch.full(p.shape[:-1], 0.01, dtype=p.dtype)

    close = dataclasses.replace(prob, sdf=hugging)
    m = joint_metrics(close, final, result, task_demos, 2, torch.Generator().manual_seed(0), 50)
    assert m["ee_variance_ratio_distant"] is None and m["variance_ratio_distant"] is None
    assert any(n.startswith("ee_variance_ratio_distant is null") for n in m["notes"])
    assert any(n.startswith("variance_ratio_distant is null: the arm") for n in m["notes"])
    json.dumps(m, allow_nan=False)


def test_joint_conditioned_jerk_ratio_against_the_same_samples(planar):
    from torch_demoopt.promp.pipeline import (
        ProMPConfig,
        promp_from_distribution,
        trajectory_gaussian,
    )

    prob, _, _, final, _ = planar
    cond = promp_from_distribution(prob.joint_distribution(final), ProMPConfig(n_basis=6))
    ref = promp_from_distribution(prob.demo_dist_joint, ProMPConfig(n_basis=6))
    goal = prob.demos_task[:, -1].mean(0)
    n = 200
    m = joint_conditioned_metrics(prob, cond, ref, goal, T, torch.Generator().manual_seed(2), n)
    assert tuple(m) == JOINT_CONDITIONED_KEYS
    gen = torch.Generator().manual_seed(2)
    lo, hi = prob.lower, prob.upper
    q = clip_to_limits(trajectory_gaussian(cond, T).sample(n, gen), lo, hi).numpy()
    y = clip_to_limits(trajectory_gaussian(ref, T).sample(n, gen), lo, hi).numpy()
    want = np.mean(np.diff(q, n=3, axis=1) ** 2) / np.mean(np.diff(y, n=3, axis=1) ** 2)
    assert_close(m["jerk_ratio"], float(want), rtol=1e-10, atol=0)
    none = joint_conditioned_metrics(prob, cond, None, goal, T, torch.Generator().manual_seed(2), n)
    assert none["jerk_ratio"] is None and none["kl_to_demos"] is None
    assert none["collision_free_rate"] == m["collision_free_rate"]  # p_g's samples come first


def test_joint_conditioned_reports_what_the_goal_search_found(planar):
    """An unreachable goal (issue 15) is marked, with the search's best clearance; without a
    search the three entries are null."""
    from torch_demoopt.promp.pipeline import ProMPConfig, promp_from_distribution

    prob, _, _, final, _ = planar
    cond = promp_from_distribution(prob.joint_distribution(final), ProMPConfig(n_basis=6))
    goal = prob.demos_task[:, -1].mean(0)
    gen = torch.Generator().manual_seed(2)
    plain = joint_conditioned_metrics(prob, cond, None, goal, T, gen, 50)
    assert (plain["reachable"], plain["best_clearance"], plain["goal_ik_error"]) == (None,) * 3
    found = {"reachable": False, "best_clearance": -0.031, "goal_ik_error": 2e-9}
    m = joint_conditioned_metrics(prob, cond, None, goal, T, gen, 50, reach=found)
    assert tuple(k for k in m if k not in ("warnings", "notes")) == JOINT_CONDITIONED_KEYS
    assert m["reachable"] is False and m["best_clearance"] == -0.031
    assert m["goal_ik_error"] == 2e-9
    json.dumps(m, allow_nan=False)
    # whether the ProMP was re-optimised: null unless the stage says
    assert plain["refined"] is None
    assert joint_conditioned_metrics(prob, cond, None, goal, T, gen, 50, refined=True)["refined"]
