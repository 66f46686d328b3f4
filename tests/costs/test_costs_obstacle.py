import pytest
import torch

from torch_demoopt.costs import ObstacleReward, collision_free
from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import GridSDF, Scene, Sphere

F64 = dict(dtype=torch.float64)


def _unit_circle_scene(eps=0.5):
    return Scene([Sphere((0.0, 0.0), 1.0)], dim=2, safety_radius=eps)


def test_reward_against_hand_computation():
    scene = _unit_circle_scene(eps=0.5)
    reward = ObstacleReward(scene.analytic_sdf, safety_radius=0.5, weight=100.0)
    # distances from the centre 2.0, 1.25, 0.5, 1.5, 0.0 -> signed distances 1, .25, -.5, .5, -1
    x = torch.tensor(
        [
            [[2.0, 0.0], [0.0, 1.25], [-0.5, 0.0]],
            [[0.9, 1.2], [0.0, 0.0], [0.0, -3.0]],
        ],
        **F64,
    )  # (N=2, T=3, 2)
    # r = -100 * max(0.5 - d, 0) / 0.5
    want = torch.tensor(
        [
            [0.0, -100 * 0.25 / 0.5, -100 * 1.0 / 0.5],
            [0.0, -100 * 1.5 / 0.5, 0.0],
        ],
        **F64,
    )
    r = reward(x)
    assert r.shape == (2, 3) and r.dtype == torch.float64
    torch.testing.assert_close(r, want, rtol=0, atol=1e-12)


def test_reward_is_scale_free_in_the_safety_radius():
    # scaling the whole scene and the trajectory by s leaves the reward unchanged
    g = torch.Generator().manual_seed(0)
    x = torch.randn(5, 11, 2, generator=g, **F64)
    r1 = ObstacleReward(_unit_circle_scene(0.3).analytic_sdf, 0.3)(x)
    big = Scene([Sphere((0.0, 0.0), 1000.0)], dim=2, safety_radius=300.0)
    r2 = ObstacleReward(big.analytic_sdf, 300.0)(1000.0 * x)
    torch.testing.assert_close(r1, r2, rtol=1e-12, atol=1e-10)
    assert float(r1.min()) < 0  # the trajectory does enter the safety margin


def test_touching_the_surface_costs_exactly_weight():
    reward = ObstacleReward(_unit_circle_scene().analytic_sdf, safety_radius=0.5, weight=7.0)
    x = torch.tensor([[[1.0, 0.0], [0.0, -1.0]]], **F64)
    torch.testing.assert_close(reward(x), torch.full((1, 2), -7.0, **F64), rtol=0, atol=1e-12)


def test_reward_with_grid_sdf_close_to_analytic_and_differentiable():
    scene = _unit_circle_scene(eps=0.5)
    grid = scene.grid_sdf((-2.0, -2.5), (2.5, 2.0), (91, 61))
    g = torch.Generator().manual_seed(1)
    x = (torch.rand(8, 20, 2, generator=g, **F64) - 0.5) * 4
    r_grid = ObstacleReward(grid, 0.5)(x)
    r_exact = ObstacleReward(scene.analytic_sdf, 0.5)(x)
    # reward is weight/eps-Lipschitz in d and d is off by at most one cell diagonal
    tol = 100.0 / 0.5 * float(grid.spacing.norm())
    torch.testing.assert_close(r_grid, r_exact, rtol=0, atol=tol)
    x.requires_grad_(True)
    ObstacleReward(grid, 0.5)(x).sum().backward()
    assert bool(torch.isfinite(x.grad).all()) and float(x.grad.abs().sum()) > 0


def test_reward_dtype_follows_input_and_float32_grid():
    scene = _unit_circle_scene()
    grid32 = scene.grid_sdf((-2.0, -2.0), (2.0, 2.0), 41, dtype=torch.float32)
    x = torch.tensor([[[0.0, 0.5], [0.0, 1.2]]], **F64)
    r = ObstacleReward(grid32, 0.5)(x)
    assert r.dtype == torch.float64
    # both points are grid vertices (spacing 0.1), so only float32 rounding remains:
    # d = -0.5 -> -100 * 1.0 / 0.5; d = 0.2 -> -100 * 0.3 / 0.5
    torch.testing.assert_close(r, torch.tensor([[-200.0, -60.0]], **F64), rtol=0, atol=1e-3)
    assert ObstacleReward(scene.analytic_sdf, 0.5)(x.float()).dtype == torch.float32


@pytest.mark.parametrize("dim", [2, 3])
def test_empty_scene_gives_zero_reward(dim):
    scene = Scene.from_config([], dim=dim, safety_radius=0.5)
    x = torch.randn(3, 9, dim, generator=torch.Generator().manual_seed(2), **F64) * 10
    grid = scene.grid_sdf(*scene.bounds_around(x[:, :4], margin=0.0), 6)  # part of x outside
    for sdf in (scene.analytic_sdf, grid):
        r = ObstacleReward(sdf, scene.safety_radius)(x)
        torch.testing.assert_close(r, torch.zeros(3, 9, **F64), rtol=0, atol=0)
    assert bool(collision_free(x, grid).all())


def test_weight_zero_gives_zero():
    x = torch.zeros(2, 3, 2, **F64)  # inside the obstacle
    r = ObstacleReward(_unit_circle_scene().analytic_sdf, 0.5, weight=0.0)(x)
    torch.testing.assert_close(r, torch.zeros(2, 3, **F64), rtol=0, atol=0)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(safety_radius=0.0), "safety_radius"),
        (dict(safety_radius=-1.0), "safety_radius"),
        (dict(safety_radius=float("nan")), "safety_radius"),
        (dict(safety_radius=True), "safety_radius"),
        (dict(weight=-1.0), "weight"),
        (dict(weight=float("inf")), "weight"),
        (dict(sdf="grid"), "callable"),
    ],
)
def test_reward_rejects_bad_arguments(kwargs, match):
    args = dict(sdf=_unit_circle_scene().analytic_sdf, safety_radius=0.5, weight=1.0)
    args.update(kwargs)
    with pytest.raises(UserInputError, match=match):
        ObstacleReward(**args)


def test_collision_free():
    sdf = _unit_circle_scene().analytic_sdf
    x = torch.tensor(
        [
            [[-3.0, 2.0], [0.0, 2.0], [3.0, 2.0]],  # clear by 1
            [[-3.0, 0.0], [0.0, 0.0], [3.0, 0.0]],  # through the centre
            [[-3.0, 1.0], [0.0, 1.0], [3.0, 1.0]],  # grazes: d = 0 at (0, 1)
            [[-3.0, 1.5], [0.0, 1.5], [3.0, 1.5]],  # clear by 0.5
        ],
        **F64,
    )
    assert collision_free(x, sdf).tolist() == [True, False, False, True]
    assert collision_free(x, sdf, margin=0.5).tolist() == [True, False, False, False]
    assert collision_free(x, sdf, margin=-0.1).tolist() == [True, False, True, True]
    grid = GridSDF.from_primitives([Sphere((0.0, 0.0), 1.0)], (-4.0, -3.0), (4.0, 3.0), (81, 61))
    assert collision_free(x, grid, margin=0.25).tolist() == [True, False, False, True]
    with pytest.raises(UserInputError, match="margin"):
        collision_free(x, sdf, margin=float("nan"))
    # one (T, dim) path is not T one-point paths
    with pytest.raises(UserInputError, match=r"pass x\[None\]"):
        collision_free(x[1], sdf)
    assert collision_free(x[1][None], sdf).tolist() == [False]
