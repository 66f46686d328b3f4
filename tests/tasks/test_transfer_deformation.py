"""`tasks.joint_promp.transfer_deformation`: the optimised change of the demos carried over to the
demos given a new goal, against closed forms."""

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.tasks.joint_promp import transfer_deformation

T, D = 15, 3
F64 = torch.float64


def _gaussian(seed: int, scale: float = 1.0) -> TrajectoryGaussian:
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(T, D, generator=g, dtype=F64)
    a = torch.randn(T * D, T * D, generator=g, dtype=F64)
    cov = scale * (a @ a.T / (T * D) + 0.1 * torch.eye(T * D, dtype=F64))
    return TrajectoryGaussian.from_flat(mean.reshape(-1), cov, D)


def _deformed(d: TrajectoryGaussian, delta: torch.Tensor, a: torch.Tensor) -> TrajectoryGaussian:
    """N(mu + delta, A Sigma A): the deformation family's member with these fields."""
    af = a.reshape(-1)
    return TrajectoryGaussian.from_flat(
        (d.mean + delta).reshape(-1), af[:, None] * d.covariance * af[None, :], D
    )


def test_no_change_gives_the_demos_given_the_goal():
    d, dg = _gaussian(0), _gaussian(1)
    out = transfer_deformation(dg, d, d)
    assert_close(out.mean, dg.mean, rtol=0, atol=1e-12)
    assert_close(out.covariance, dg.covariance, rtol=0, atol=1e-12)


def test_shift_kept_before_the_fade_removed_at_the_end_and_scales_applied():
    d, dg = _gaussian(0), _gaussian(1, scale=0.5)
    t = torch.arange(T, dtype=F64)
    delta = torch.stack([torch.sin(t / 3.0), 0.5 + 0 * t, t / T], dim=-1)  # (T, D)
    a = 0.5 + 0.5 * torch.rand(T, D, generator=torch.Generator().manual_seed(2), dtype=F64)
    out = transfer_deformation(dg, d, _deformed(d, delta, a), fade=0.5)
    first_half = t / (T - 1) <= 0.5
    assert_close(out.mean[first_half], (dg.mean + delta)[first_half], rtol=0, atol=1e-12)
    assert_close(out.mean[-1], dg.mean[-1], rtol=0, atol=1e-12)  # the end is the goal's
    af = a.reshape(-1)
    assert_close(out.covariance, af[:, None] * dg.covariance * af[None, :], rtol=0, atol=1e-12)


def test_the_fade_is_smooth():
    """The removed part is w(t) delta(T-1) with w the quintic smoothstep (flat to second
    order at both ends), rising monotonically from 0 to 1."""
    d, dg = _gaussian(0), _gaussian(1)
    delta = torch.ones(T, D, dtype=F64)
    removed = (dg.mean + delta) - transfer_deformation(
        dg, d, _deformed(d, delta, torch.ones(T, D, dtype=F64)), fade=0.0
    ).mean
    w = removed[:, 0]
    z = torch.linspace(0.0, 1.0, T, dtype=F64)
    assert_close(w, z**3 * (10 - 15 * z + 6 * z**2), rtol=0, atol=1e-12)
    assert bool((w.diff() >= 0).all()) and float(w[0]) == 0.0 and abs(float(w[-1]) - 1.0) < 1e-12


@pytest.mark.slow
def test_kuka_box_1_of_setting_b_is_reached_smoothly_and_clear():
    """End to end (issue 15): setting B, seed 0, the ProMP conditioned on box 1. Conditioning
    the optimised ProMP itself collided there (whole-arm collision-free 0.000) and swung
    A1 by 1.5 rad in one step (joint jerk ratio 8.1 against the demos' ProMP given box 1);
    with the transfer: 1.000 and 1.33."""
    from cli_helpers import compose

    from torch_demoopt.config.schema import check_choices
    from torch_demoopt.optim.optimize import optimize
    from torch_demoopt.promp.pipeline import trajectory_gaussian
    from torch_demoopt.tasks import build_joint_task, build_problem
    from torch_demoopt.tasks.joint_promp import joint_promp_stage

    conf = compose(
        [
            "task=pick_place",
            "scene=pick_place_b",
            "robot=kuka_iiwa14",
            "space=joint",
            "promp.condition_on=[1]",
            "promp.samples=300",
        ]
    )
    check_choices(conf)  # resolves window.consensus=auto, as the entry point does
    jt = build_joint_task(conf, build_problem(conf))
    result = optimize(
        jt.demo_dist,
        jt.reward_fn,
        conf.optimizer,
        conf.window,
        conf.merge,
        generator=torch.Generator().manual_seed(0),
        project=jt.project,
    )
    stage, cond = joint_promp_stage(conf, jt, result.final, torch.Generator().manual_seed(3))
    box = cond["box_1"]
    assert box["collision_free_rate"] >= 0.95, box
    assert box["ee_goal_error"] < 0.01 and box["ee_start_error"] < 0.01, box
    assert box["jerk_ratio"] <= 2.0, box
    # no lunge: the conditioned mean moves no joint by more than 0.5 rad in one step
    mean = trajectory_gaussian(stage.conditioned["box_1"], jt.demo_dist.T).mean
    assert float(mean.diff(dim=0).abs().max()) < 0.5
