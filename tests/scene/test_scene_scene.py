import warnings

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import FAR_DISTANCE, Box, GridSDF, Scene, Sphere, union_sdf

F64 = dict(dtype=torch.float64)

CONFIG_2D = [
    {"kind": "circle", "center": [-20, 5], "radius": 3},
    {"kind": "box", "center": [10, -4], "size": [6, 2]},
]


def test_from_config_builds_primitives_and_analytic_sdf():
    scene = Scene.from_config(CONFIG_2D, dim=2, safety_radius=1.5)
    assert scene.obstacles == (Sphere((-20.0, 5.0), 3.0), Box((10.0, -4.0), (6.0, 2.0)))
    assert scene.dim == 2 and scene.safety_radius == 1.5 and not scene.is_empty
    p = torch.tensor([[[-20.0, 9.0], [15.0, -4.0]]], **F64)  # (1, 2, 2)
    # (-20, 9): 4 from the circle centre -> 1; (15, -4): 2 right of the box face x = 13
    torch.testing.assert_close(
        scene.analytic_sdf(p), torch.tensor([[1.0, 2.0]], **F64), rtol=0, atol=1e-12
    )


def test_bounds_around_covers_points_and_obstacles_with_margin():
    scene = Scene.from_config(CONFIG_2D, dim=2, safety_radius=1.5)
    demos = torch.tensor([[[0.0, 0.0], [30.0, 1.0]], [[5.0, -10.0], [2.0, 20.0]]], **F64)
    lower, upper = scene.bounds_around(demos, margin=2.0)
    # x: circle reaches -23, points reach 30; y: points reach -10 and 20
    torch.testing.assert_close(lower, torch.tensor([-25.0, -12.0], **F64), rtol=0, atol=0)
    torch.testing.assert_close(upper, torch.tensor([32.0, 22.0], **F64), rtol=0, atol=0)
    lower, upper = scene.bounds_around(demos[:, :1, :].float(), margin=0.0)
    assert lower.dtype == torch.float32
    # x: circle -23 .. box 13; y: box bottom -5 .. circle top 8 vs points -10 .. 0
    torch.testing.assert_close(lower, torch.tensor([-23.0, -10.0]), rtol=0, atol=0)
    torch.testing.assert_close(upper, torch.tensor([13.0, 8.0]), rtol=0, atol=0)


def test_bounds_around_rejects_bad_input():
    scene = Scene.from_config(CONFIG_2D, dim=2, safety_radius=1.5)
    with pytest.raises(UserInputError, match="margin"):
        scene.bounds_around(torch.zeros(3, 2), margin=-1.0)
    with pytest.raises(UserInputError, match="NaN"):
        scene.bounds_around(torch.tensor([[0.0, float("nan")]]), margin=1.0)
    with pytest.raises(ValueError, match="2-D"):
        scene.bounds_around(torch.zeros(3, 3), margin=1.0)
    with pytest.raises(UserInputError, match="at least one"):
        Scene([], 2, 1.0).bounds_around(torch.zeros(0, 2), margin=1.0)


def test_grid_sdf_is_cached_and_matches_analytic():
    scene = Scene.from_config(CONFIG_2D, dim=2, safety_radius=1.5)
    demos = torch.tensor([[[0.0, 0.0], [30.0, 1.0]]], **F64)
    lower, upper = scene.bounds_around(demos, margin=3.0)
    grid = scene.grid_sdf(lower, upper, (113, 41))
    assert isinstance(grid, GridSDF) and grid.values.shape == (41, 113)
    assert scene.grid_sdf(lower.tolist(), tuple(upper.tolist()), [113, 41]) is grid
    assert scene.grid_sdf(lower, upper, (113, 42)) is not grid
    g32 = scene.grid_sdf(lower, upper, (113, 41), dtype=torch.float32)
    assert g32 is not grid and g32.dtype == torch.float32
    gen = torch.Generator().manual_seed(0)
    p = lower + torch.rand(500, 2, generator=gen, **F64) * (upper - lower)
    err = (grid(p) - scene.analytic_sdf(p)).abs().max()
    assert float(err) <= float(grid.spacing.norm())


def test_grid_sdf_warns_when_an_obstacle_leaves_the_grid():
    scene = Scene.from_config(CONFIG_2D, dim=2, safety_radius=1.5)
    with pytest.warns(UserWarning, match="obstacle 0"):
        scene.grid_sdf((-21.0, -10.0), (20.0, 10.0), 10)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene.grid_sdf((-24.0, -10.0), (20.0, 10.0), 10)


@pytest.mark.parametrize("dim", [2, 3])
def test_empty_scene_is_far_and_never_nan(dim):
    scene = Scene.from_config([], dim=dim, safety_radius=0.5)
    assert scene.is_empty
    p = torch.randn(4, 7, dim, generator=torch.Generator().manual_seed(1), **F64)
    far = torch.full((4, 7), FAR_DISTANCE, **F64)
    torch.testing.assert_close(scene.analytic_sdf(p), far, rtol=0, atol=0)
    lower, upper = scene.bounds_around(p, margin=0.1)
    grid = scene.grid_sdf(lower, upper, 5)
    torch.testing.assert_close(grid(p), far, rtol=1e-12, atol=0)
    outside = grid(p * 100)
    assert bool(torch.isfinite(outside).all()) and bool((outside >= FAR_DISTANCE).all())


def test_scene_validates_arguments():
    with pytest.raises(UserInputError, match="dim"):
        Scene([], dim=4, safety_radius=1.0)
    with pytest.raises(UserInputError, match="safety_radius"):
        Scene([], dim=2, safety_radius=0.0)
    with pytest.raises(UserInputError, match="safety_radius"):
        Scene([], dim=2, safety_radius=float("nan"))
    with pytest.raises(UserInputError, match="obstacle 1 is 3-D"):
        Scene([Sphere((0.0, 0.0), 1.0), Sphere((0.0, 0.0, 0.0), 1.0)], dim=2, safety_radius=1.0)
    with pytest.raises(UserInputError, match="obstacle 0 is a dict"):
        Scene([{"kind": "circle"}], dim=2, safety_radius=1.0)
    with pytest.raises(UserInputError, match="list"):
        Scene.from_config({"kind": "circle", "center": [0, 0], "radius": 1}, 2, 1.0)
    with pytest.raises(ValueError, match="2-D"):
        Scene([], dim=2, safety_radius=1.0).analytic_sdf(torch.zeros(3))


def test_union_in_3d_scene_matches_primitives():
    cfg = [
        {"kind": "sphere", "center": [0.0, 0.0, 0.5], "radius": 0.2},
        {"kind": "box", "center": [0.5, 0.0, 0.0], "size": [0.2, 0.4, 0.6]},
    ]
    scene = Scene.from_config(cfg, dim=3, safety_radius=0.05)
    p = torch.tensor([[0.0, 0.0, 1.0], [0.5, 0.0, -0.5], [0.35, 0.0, 0.35]], **F64)
    want = union_sdf([Sphere((0.0, 0.0, 0.5), 0.2), Box((0.5, 0.0, 0.0), (0.2, 0.4, 0.6))], p)
    torch.testing.assert_close(scene.analytic_sdf(p), want, rtol=0, atol=0)
    # hand values: 0.5 - 0.2 (sphere); 0.5 - 0.3 (box face z = -0.3); box edge at
    # (0.4, *, 0.3): sqrt(0.05^2 + 0.05^2), closer than the sphere (sqrt(0.145) - 0.2)
    hand = torch.tensor([0.3, 0.2, (0.05**2 + 0.05**2) ** 0.5], **F64)
    torch.testing.assert_close(want, hand, rtol=0, atol=1e-12)


def test_place_on_demo_mean_interpolates_the_mean_and_keeps_explicit_centres():
    from torch_demoopt.scene.scene import place_on_demo_mean

    mean = torch.stack([torch.arange(5.0), 10 * torch.arange(5.0)], -1).double()  # (5, 2)
    entries = [
        {"kind": "circle", "center": None, "on_demo_mean": 0.375, "radius": 1.0},
        {"kind": "circle", "center": [7.0, 8.0], "on_demo_mean": 0.5, "radius": 1.0},
        {"kind": "box", "center": [0.0, 0.0], "size": [1.0, 1.0]},
    ]
    placed = place_on_demo_mean(entries, mean)
    assert placed[0] == {"kind": "circle", "center": [1.5, 15.0], "radius": 1.0}  # t = 1.5
    assert placed[1] == {"kind": "circle", "center": [7.0, 8.0], "radius": 1.0}
    assert placed[2] is entries[2]
    assert place_on_demo_mean([{"kind": "circle", "on_demo_mean": 1, "radius": 1}], mean)[0][
        "center"
    ] == [4.0, 40.0]
    for bad in (1.5, -0.1, "mid", True):
        with pytest.raises(UserInputError, match="obstacle 0: on_demo_mean must be a phase"):
            place_on_demo_mean([{"kind": "circle", "on_demo_mean": bad, "radius": 1}], mean)
