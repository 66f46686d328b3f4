import math

import pytest
import torch
from omegaconf import OmegaConf

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import (
    FAR_DISTANCE,
    Box,
    Circle,
    Scene,
    Sphere,
    primitive_from_dict,
    union_sdf,
)

F64 = dict(dtype=torch.float64)


def test_sphere_sdf_hand_values_2d():
    c = Circle(center=[1.0, 2.0], radius=3.0)
    p = torch.tensor([[1.0, 2.0], [4.0, 2.0], [7.0, 10.0], [1.0, 3.0]], **F64)
    torch.testing.assert_close(
        c.sdf(p), torch.tensor([-3.0, 0.0, 7.0, -2.0], **F64), rtol=0, atol=1e-12
    )


def test_sphere_sdf_hand_values_3d_and_batch_shape():
    s = Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
    p = torch.tensor([[[1.0, 2.0, 2.0], [0.0, 0.0, 0.5]]], **F64)  # (1, 2, 3)
    d = s.sdf(p)
    assert d.shape == (1, 2)
    torch.testing.assert_close(d, torch.tensor([[2.0, -0.5]], **F64), rtol=0, atol=1e-12)


def test_box_sdf_hand_values_2d_inside_face_corner():
    # x in [-1, 3], y in [-2, 0]
    b = Box(center=[1.0, -1.0], size=[4.0, 2.0])
    p = torch.tensor(
        [
            [1.0, -1.0],  # centre: nearest faces are y = -2 and y = 0, 1 away
            [1.0, -0.5],  # inside, 0.5 below the top face
            [2.5, -1.0],  # inside, 0.5 from the right face
            [5.0, -1.0],  # outside the right face by 2
            [0.0, 4.0],  # outside the top face by 4
            [6.0, 3.0],  # outside corner (3, 0): sqrt(3^2 + 3^2)
            [3.0, -1.5],  # on the right face
            [-2.0, -6.0],  # outside corner (-1, -2): sqrt(1 + 16)
        ],
        **F64,
    )
    want = torch.tensor([-1.0, -0.5, -0.5, 2.0, 4.0, math.sqrt(18.0), 0.0, math.sqrt(17.0)], **F64)
    torch.testing.assert_close(b.sdf(p), want, rtol=0, atol=1e-12)


def test_box_sdf_hand_values_3d_edge_and_corner():
    b = Box(center=(0.0, 0.0, 0.0), size=(2.0, 4.0, 6.0))  # half sizes (1, 2, 3)
    p = torch.tensor(
        [
            [4.0, 6.0, 3.0],  # over the edge x=1, y=2: sqrt(9 + 16) = 5
            [2.0, 6.0, 7.0],  # over the corner: sqrt(1 + 16 + 16)
            [2.0, 3.0, 0.0],  # edge: sqrt(2)
            [0.5, 0.0, 0.0],  # inside, 0.5 from the x face
            [1.0, 0.0, 0.0],  # on the x face
        ],
        **F64,
    )
    want = torch.tensor([5.0, math.sqrt(33.0), math.sqrt(2.0), -0.5, 0.0], **F64)
    torch.testing.assert_close(b.sdf(p), want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_box_sdf_matches_brute_force_distance_to_the_surface(dim):
    """Independent check: min distance to a dense sampling of the box surface, signed by an
    inside test."""
    g = torch.Generator().manual_seed(0)
    center = torch.tensor([0.3, -0.2, 0.1][:dim], **F64)
    size = torch.tensor([1.0, 0.6, 0.8][:dim], **F64)
    box = Box(center=center.tolist(), size=size.tolist())
    n = 401 if dim == 2 else 81
    axes = [torch.linspace(-0.5, 0.5, n, **F64) * s for s in size]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, dim)
    on_surface = (grid.abs() >= size / 2 - 1e-12).any(dim=-1)
    surface = grid[on_surface] + center  # (S, dim)
    pts = center + (torch.rand(200, dim, generator=g, **F64) - 0.5) * 2.5 * size
    brute = torch.cdist(pts, surface).amin(dim=-1)
    inside = ((pts - center).abs() < size / 2).all(dim=-1)
    brute = torch.where(inside, -brute, brute)
    step = float(size.max()) / (n - 1)
    # the sampled surface is within step*sqrt(dim)/2 of every true surface point
    torch.testing.assert_close(box.sdf(pts), brute, rtol=0, atol=step * math.sqrt(dim) / 2 + 1e-9)


def test_union_sdf_is_min_and_empty_is_far():
    prims = [Sphere((0.0, 0.0), 1.0), Box((3.0, 0.0), (1.0, 1.0))]
    p = torch.tensor([[0.0, 2.0], [3.0, 2.0], [1.5, 0.0]], **F64)
    # (0,2): sphere 1, box corner (2.5, 0.5): sqrt(2.5^2 + 1.5^2)
    # (3,2): sphere sqrt(13) - 1, box 1.5; (1.5, 0): sphere 0.5, box 1.0
    want = torch.tensor([1.0, 1.5, 0.5], **F64)
    torch.testing.assert_close(union_sdf(prims, p), want, rtol=0, atol=1e-12)
    empty = union_sdf([], p)
    assert empty.shape == (3,) and empty.dtype == torch.float64
    torch.testing.assert_close(empty, torch.full((3,), FAR_DISTANCE, **F64), rtol=0, atol=0)


def test_sdf_follows_points_dtype_and_gradient_is_unit_outside():
    b = Box((0.0, 0.0), (2.0, 2.0))
    p = torch.tensor([[3.0, 4.0], [2.0, 0.5]], **F64, requires_grad=True)
    b.sdf(p).sum().backward()
    # nearest points (1, 1) and (1, 0.5): unit vectors away from them
    want = torch.tensor([[2.0, 3.0], [1.0, 0.0]], **F64)
    want = want / want.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(p.grad, want, rtol=0, atol=1e-12)
    assert Sphere((0.0, 0.0), 1.0).sdf(torch.zeros(4, 2)).dtype == torch.float32
    assert b.sdf(torch.zeros(4, 2)).dtype == torch.float32


def test_circle_is_sphere_and_direct_construction_validates():
    assert Circle is Sphere
    with pytest.raises(UserInputError, match="radius"):
        Sphere((0.0, 0.0), -1.0)
    with pytest.raises(UserInputError, match="size"):
        Box((0.0, 0.0), (1.0, 2.0, 3.0))
    with pytest.raises(UserInputError, match="size"):
        Box((0.0, 0.0), (1.0, 0.0))
    with pytest.raises(UserInputError, match="center"):
        Sphere((0.0, float("nan")), 1.0)


def test_primitive_from_dict_parses_every_kind():
    assert primitive_from_dict({"kind": "circle", "center": [-20, 5], "radius": 3}, 2) == Sphere(
        (-20.0, 5.0), 3.0
    )
    assert primitive_from_dict({"kind": "sphere", "center": [1, 2, 3], "radius": 0.5}, 3) == Sphere(
        (1.0, 2.0, 3.0), 0.5
    )
    assert primitive_from_dict({"kind": "box", "center": [0, 1], "size": [2, 4]}, 2) == Box(
        (0.0, 1.0), (2.0, 4.0)
    )
    # Hydra/OmegaConf containers are mappings and sequences too
    cfg = OmegaConf.create({"kind": "box", "center": [0, 1, 2], "size": [1, 1, 1]})
    assert primitive_from_dict(cfg, 3) == Box((0.0, 1.0, 2.0), (1.0, 1.0, 1.0))


GOOD = [
    {"kind": "circle", "center": [0.0, 0.0], "radius": 1.0},
    {"kind": "box", "center": [3.0, 0.0], "size": [1.0, 2.0]},
]

BAD = [
    ({"kind": "cylinder", "center": [0, 0], "radius": 1}, "kind"),
    ({"kind": "Circle", "center": [0, 0], "radius": 1}, "kind"),
    ({"center": [0, 0], "radius": 1}, "kind"),
    ({"kind": "circle", "center": [0, 0]}, "radius"),
    ({"kind": "circle", "radius": 1}, "center"),
    ({"kind": "box", "center": [0, 0]}, "size"),
    ({"kind": "circle", "center": [0, 0, 0], "radius": 1}, "center"),
    ({"kind": "box", "center": [0], "size": [1, 1]}, "center"),
    ({"kind": "box", "center": [0, 0], "size": [1, 1, 1]}, "size"),
    ({"kind": "circle", "center": [0, 0], "radius": 0}, "radius"),
    ({"kind": "circle", "center": [0, 0], "radius": -2}, "radius"),
    ({"kind": "circle", "center": [0, 0], "radius": "3"}, "radius"),
    ({"kind": "circle", "center": [0, 0], "radius": True}, "radius"),
    ({"kind": "circle", "center": [0, float("nan")], "radius": 1}, "center"),
    ({"kind": "circle", "center": "0, 0", "radius": 1}, "center"),
    ({"kind": "box", "center": [0, 0], "size": [1, 0]}, "size"),
    ({"kind": "box", "center": [0, 0], "size": [1, -1]}, "size"),
    ({"kind": "circle", "center": [0, 0], "radius": 1, "rotation": 0.3}, "rotation"),
    ({"kind": "box", "center": [0, 0], "size": [1, 1], "radius": 1}, "radius"),
    ([0, 0, 1], "mapping"),
]


@pytest.mark.parametrize("entry,key", BAD)
def test_bad_obstacle_entry_names_index_and_key(entry, key):
    with pytest.raises(UserInputError, match="obstacle 2") as info:
        Scene.from_config([*GOOD, entry], dim=2, safety_radius=0.5)
    assert key in str(info.value)


def test_circle_in_3d_is_rejected_with_index():
    with pytest.raises(UserInputError, match="obstacle 0.*circle.*sphere"):
        Scene.from_config([{"kind": "circle", "center": [0, 0, 0], "radius": 1}], 3, 0.1)
