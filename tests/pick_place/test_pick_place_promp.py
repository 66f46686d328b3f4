"""The ProMP stage (promp/pipeline.py) and the conditioned metrics (metrics.py)."""

import io

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.metrics import CONDITIONED_KEYS, conditioned_metrics
from torch_demoopt.promp import ProMP
from torch_demoopt.promp.pipeline import (
    ProMPConfig,
    check_goal_ids,
    condition_on_goal,
    goal_key,
    promp_from_distribution,
    run_promp_stage,
    trajectory_gaussian,
)

F64 = torch.float64
T, D = 8, 3


def smooth_gaussian(seed=0, scale=0.05):
    """A smooth-in-time trajectory Gaussian (T, D) with correlated DoFs."""
    g = torch.Generator().manual_seed(seed)
    z = torch.linspace(0, 1, T, dtype=F64)
    k = torch.exp(-0.5 * (z[:, None] - z[None]) ** 2 / 0.3**2) + 1e-3 * torch.eye(T, dtype=F64)
    a = torch.randn(D, D, generator=g, dtype=F64)
    cov = torch.kron(k, a @ a.T / D + 0.2 * torch.eye(D, dtype=F64)) * scale**2
    mean = torch.stack([z, z**2, torch.sin(3 * z)], dim=1)
    return TrajectoryGaussian(mean, 0.5 * (cov + cov.T))


def gaussian_condition_on_last_step(dist, goal, std):
    """Independent closed form: N(mu, S) conditioned on x_T = goal + N(0, std^2 I)."""
    mu, S = dist.flat_mean, dist.covariance
    idx = torch.arange((T - 1) * D, T * D)
    gain = S[:, idx] @ torch.linalg.inv(S[idx][:, idx] + std**2 * torch.eye(D, dtype=F64))
    return mu + gain @ (goal - mu[idx]), S - gain @ S[idx]


def test_full_basis_promp_reproduces_the_distribution():
    dist = smooth_gaussian()
    p = promp_from_distribution(dist, ProMPConfig(n_basis=None, sigma_w_reg=1e-9, ridge=1e-10))
    assert p.n_basis == T and p.n_dofs == D
    back = trajectory_gaussian(p, T)
    assert_close(back.mean, dist.mean, rtol=0, atol=1e-6)
    assert_close(back.covariance, dist.covariance, rtol=0, atol=1e-6 * float(dist.covariance.max()))


def test_conditioning_on_the_end_point_is_gaussian_conditioning():
    dist = smooth_gaussian(1)
    goal = torch.tensor([1.1, 0.9, 0.2], dtype=F64)
    cfg = ProMPConfig(n_basis=None, sigma_w_reg=1e-9, ridge=1e-10, observation_std=0.01)
    cond = condition_on_goal(promp_from_distribution(dist, cfg), goal, 0.01, 1.0)
    mu, S = gaussian_condition_on_last_step(dist, goal, 0.01)
    got = trajectory_gaussian(cond, T)
    assert_close(got.flat_mean, mu, rtol=0, atol=1e-5)
    assert_close(got.covariance, S, rtol=0, atol=1e-5 * float(dist.covariance.max()))
    # the end point sits at the goal, up to the shrinkage of the observation noise
    m = conditioned_metrics(
        cond,
        None,
        goal,
        lambda x: torch.ones(x.shape[:-1], dtype=F64),
        0.01,
        T,
        torch.Generator().manual_seed(0),
        n_samples=50,
    )
    assert_close(
        torch.tensor(m["goal_error"], dtype=F64), (mu[-D:] - goal).norm(), rtol=1e-4, atol=1e-9
    )


def test_run_promp_stage_picks_goals_and_conditions_both_promps():
    dist, demos = smooth_gaussian(2), smooth_gaussian(3)
    goals = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 0.1], [1.2, 0.8, 0.3]], dtype=F64)
    stage = run_promp_stage(dist, demos, goals, ProMPConfig(n_basis=6, condition_on=[3, 2]))
    assert list(stage.conditioned) == ["box_3", "box_2"] == list(stage.demos_conditioned)
    assert_close(stage.goals["box_2"], goals[1])
    assert stage.optimised.n_basis == 6 and stage.condition_seconds > 0
    for key, g in stage.goals.items():
        end = stage.conditioned[key].marginals(torch.tensor([1.0], dtype=F64))[0][0]
        assert float((end - g).norm()) < 0.01
        ref = condition_on_goal(stage.demos, g, 0.001)
        assert_close(stage.demos_conditioned[key].mu_w, ref.mu_w)
    # state dict: plain tensors, loadable with weights_only=True, ProMPs rebuild
    buf = io.BytesIO()
    torch.save(stage.state_dict(), buf)
    buf.seek(0)
    sd = torch.load(buf, weights_only=True)
    again = ProMP.from_state_dict(sd["conditioned"]["box_3"])
    assert_close(again.mu_w, stage.conditioned["box_3"].mu_w)
    assert_close(sd["goals"]["box_3"], goals[2])


def test_conditioned_metrics_against_independent_values():
    dist = smooth_gaussian(4)
    p = promp_from_distribution(dist, ProMPConfig(n_basis=5))
    goal = dist.mean[-1] + 0.01
    cond = condition_on_goal(p, goal, 0.001)
    free = conditioned_metrics(
        cond,
        cond,
        goal,
        lambda x: torch.ones(x.shape[:-1], dtype=F64),
        2.0,
        T,
        torch.Generator().manual_seed(0),
        n_samples=200,
    )
    assert tuple(free) == CONDITIONED_KEYS
    # distance 1 everywhere: never touching, never beyond a safety radius of 2
    assert free["collision_free_rate"] == 1.0 and free["safety_free_rate"] == 0.0
    assert_close(
        torch.tensor(free["kl_to_demos"], dtype=F64),
        torch.tensor(0.0, dtype=F64),
        rtol=0,
        atol=1e-8,
    )
    _, var = cond.marginals(torch.tensor([1.0], dtype=F64))
    assert_close(torch.tensor(free["end_std"], dtype=F64), var.sum().sqrt())
    # a plane z = 0.5: the fraction of samples whose every z stays below it, by counting
    plane = conditioned_metrics(
        cond,
        None,
        goal,
        lambda x: 0.5 - x[..., 2],
        0.0,
        T,
        torch.Generator().manual_seed(1),
        n_samples=400,
    )
    x = trajectory_gaussian(cond, T).sample(400, torch.Generator().manual_seed(1))
    assert plane["collision_free_rate"] == float((x[..., 2] < 0.5).all(1).double().mean())
    assert plane["kl_to_demos"] is None
    # against a different reference: KL(p_g || d_g), in that direction, by torch
    from torch.distributions import MultivariateNormal, kl_divergence

    ref = condition_on_goal(p, goal + 0.05, 0.05)  # another goal and noise: another covariance
    two = conditioned_metrics(cond, ref, goal, lambda x: 0.5 - x[..., 2], 0.0, T)

    def mvn(promp):
        g = trajectory_gaussian(promp, T)
        return MultivariateNormal(g.flat_mean, g.covariance)

    want = float(kl_divergence(mvn(cond), mvn(ref)))
    assert abs(two["kl_to_demos"] - want) <= 1e-6 * want
    assert abs(want - float(kl_divergence(mvn(ref), mvn(cond)))) > 1e-3 * want  # not symmetric


@pytest.mark.parametrize(
    "cfg, match",
    [
        (ProMPConfig(n_basis=1), "n_basis"),
        (ProMPConfig(observation_std=0.0), "observation_std"),
        (ProMPConfig(phase=1.5), "phase"),
        (ProMPConfig(samples=0), "samples"),
        (ProMPConfig(condition_on=[0]), r"goal\(s\) \[0\] do not exist"),
        (ProMPConfig(condition_on=[4]), r"goals 1..3"),
        (ProMPConfig(condition_on=[1, 1]), "twice"),
    ],
)
def test_bad_promp_settings(cfg, match):
    goals = torch.zeros(3, D, dtype=F64)
    with pytest.raises(UserInputError, match=match):
        run_promp_stage(smooth_gaussian(), smooth_gaussian(1), goals, cfg)


def test_goal_helpers():
    assert goal_key(4) == "box_4"
    assert check_goal_ids([2, 5], 5) == [2, 5]
    with pytest.raises(UserInputError, match="list of goal numbers"):
        check_goal_ids(["a"], 5)
    p = promp_from_distribution(smooth_gaussian(), ProMPConfig(n_basis=4))
    with pytest.raises(UserInputError, match="3 coordinates"):
        condition_on_goal(p, torch.zeros(2, dtype=F64))
