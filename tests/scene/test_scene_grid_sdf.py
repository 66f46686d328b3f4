import math
import warnings

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import Box, GridSDF, Sphere, union_sdf

F64 = dict(dtype=torch.float64)


def _uniform(g, n, lower, upper):
    lower = torch.as_tensor(lower, **F64)
    upper = torch.as_tensor(upper, **F64)
    return lower + torch.rand(n, lower.numel(), generator=g, **F64) * (upper - lower)


def _vertices(grid: GridSDF) -> torch.Tensor:
    """(Z, Y, X, dim) / (Y, X, dim) world positions of the vertices, built independently."""
    axes = [
        grid.lower[i] + torch.arange(n, **F64) * grid.spacing[i]
        for i, n in enumerate(grid.resolution)
    ]
    if grid.dim == 2:
        y, x = torch.meshgrid(axes[1], axes[0], indexing="ij")
        return torch.stack([x, y], dim=-1)
    z, y, x = torch.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return torch.stack([x, y, z], dim=-1)


PRIMS_2D = [Sphere((1.0, 0.5), 0.7), Box((-1.5, 0.2), (1.0, 0.6))]
LOWER_2D, UPPER_2D, RES_2D = (-3.0, -1.0), (3.5, 2.0), (131, 41)  # spacing (0.05, 0.075)

PRIMS_3D = [Sphere((0.2, -0.3, 0.5), 0.6), Box((1.2, 0.5, 0.3), (0.6, 0.4, 0.8))]
LOWER_3D, UPPER_3D, RES_3D = (-1.5, -1.0, -0.5), (2.0, 1.2, 1.5), (36, 12, 21)
# spacing (0.1, 0.2, 0.1)


@pytest.mark.parametrize(
    "prims,lower,upper,res",
    [(PRIMS_2D, LOWER_2D, UPPER_2D, RES_2D), (PRIMS_3D, LOWER_3D, UPPER_3D, RES_3D)],
    ids=["2d", "3d"],
)
def test_grid_matches_analytic_on_anisotropic_grid(prims, lower, upper, res):
    grid = GridSDF.from_primitives(prims, lower, upper, res)
    assert grid.values.shape == tuple(reversed(res))  # (Y, X) / (Z, Y, X)
    assert grid.resolution == res
    spacing = torch.tensor(
        [(h - l) / (n - 1) for l, h, n in zip(lower, upper, res, strict=True)], **F64
    )
    torch.testing.assert_close(grid.spacing, spacing, rtol=0, atol=1e-12)

    # at the vertices the interpolant reproduces the sampled analytic values
    v = _vertices(grid)
    torch.testing.assert_close(grid(v), union_sdf(prims, v), rtol=0, atol=1e-10)
    torch.testing.assert_close(grid.values, union_sdf(prims, v), rtol=0, atol=1e-12)

    # anywhere inside: the interpolant is a convex combination of vertex values of a
    # 1-Lipschitz function, so it is within one cell diagonal of the truth
    g = torch.Generator().manual_seed(1)
    p = _uniform(g, 2000, lower, upper)
    err = (grid(p) - union_sdf(prims, p)).abs()
    assert float(err.max()) <= float(spacing.norm())
    # and much better away from kinks: a loose check that it is not merely bounded
    assert float(err.median()) <= 0.1 * float(spacing.norm())


def test_multilinear_function_is_reproduced_exactly_2d():
    # bilinear interpolation is exact for span{1, x, y, xy}; the coefficients differ per
    # axis so a swapped axis fails
    def f(p):
        x, y = p[..., 0], p[..., 1]
        return 1.0 + 2.0 * x - 3.0 * y + 0.5 * x * y

    grid = GridSDF.from_function(f, (-2.0, 1.0), (4.0, 2.5), (7, 4))
    p = _uniform(torch.Generator().manual_seed(2), 500, (-2.0, 1.0), (4.0, 2.5))
    torch.testing.assert_close(grid(p), f(p), rtol=0, atol=1e-11)


def test_multilinear_function_is_reproduced_exactly_3d():
    def f(p):
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        return 0.3 + 2.0 * x - 3.0 * y + 0.7 * z + 0.5 * x * y * z - 1.1 * y * z

    lower, upper = (-2.0, 1.0, 0.0), (4.0, 2.5, 0.5)
    grid = GridSDF.from_function(f, lower, upper, (7, 4, 3))
    p = _uniform(torch.Generator().manual_seed(3), 500, lower, upper)
    torch.testing.assert_close(grid(p), f(p), rtol=0, atol=1e-11)


def test_hand_built_values_layout_y_x():
    # values[j, i] is the vertex at x = lower_x + i*hx, y = lower_y + j*hy
    values = torch.tensor([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]], **F64)  # (Y=2, X=3)
    grid = GridSDF(values, lower=(0.0, 0.0), upper=(2.0, 5.0))
    p = torch.tensor([[2.0, 0.0], [0.0, 5.0], [1.5, 2.5]], **F64)
    torch.testing.assert_close(grid(p), torch.tensor([2.0, 10.0, 6.5], **F64), rtol=0, atol=1e-12)


def _cell_interior_points(grid: GridSDF, g, n):
    """Points at cell centres jittered by < 0.3 cells: away from the interpolant's kinks."""
    res = torch.tensor(grid.resolution)
    cells = torch.stack([torch.randint(0, int(r) - 1, (n,), generator=g) for r in res], dim=-1)
    jitter = (torch.rand(n, grid.dim, generator=g, **F64) - 0.5) * 0.6
    return grid.lower + (cells.to(torch.float64) + 0.5 + jitter) * grid.spacing


@pytest.mark.parametrize(
    "prims,lower,upper,res",
    [
        (PRIMS_2D, LOWER_2D, UPPER_2D, (14, 9)),
        (PRIMS_3D, LOWER_3D, UPPER_3D, (8, 5, 6)),
    ],
    ids=["2d", "3d"],
)
def test_gradcheck_inside_and_outside(prims, lower, upper, res):
    grid = GridSDF.from_primitives(prims, lower, upper, res)
    g = torch.Generator().manual_seed(4)
    p_in = _cell_interior_points(grid, g, 12)
    assert torch.autograd.gradcheck(grid, (p_in.requires_grad_(),), eps=1e-6, atol=1e-8)

    # outside: push one axis (then two) beyond the box by 0.3..1.0 world units
    base = _cell_interior_points(grid, g, 12)
    width = grid.upper - grid.lower
    p_out = base.clone()
    shift = 0.3 + 0.7 * torch.rand(12, **F64, generator=g)
    p_out[:6, 0] = grid.upper[0] + shift[:6]
    p_out[6:, 1] = grid.lower[1] - shift[6:]
    p_out[9:, 0] = grid.lower[0] - shift[9:]  # corners regions
    assert ((p_out < grid.lower) | (p_out > grid.upper)).any(dim=-1).all()
    assert width.min() > 0
    assert torch.autograd.gradcheck(grid, (p_out.requires_grad_(),), eps=1e-6, atol=1e-8)


def test_gradient_matches_analytic_sphere_gradient():
    center = torch.tensor([0.5, -0.2, 0.1], **F64)
    sphere = Sphere(tuple(center.tolist()), 0.5)
    lower, upper, res = (-1.0, -1.5, -0.9), (2.0, 1.1, 1.1), (61, 53, 41)  # spacing 0.05
    grid = GridSDF.from_primitives([sphere], lower, upper, res)
    g = torch.Generator().manual_seed(5)
    direction = torch.randn(200, 3, generator=g, **F64)
    direction = direction / direction.norm(dim=-1, keepdim=True)
    radius = 0.3 + 0.5 * torch.rand(200, 1, generator=g, **F64)  # stay off the centre kink
    p = (center + radius * direction).reshape(10, 20, 3)
    grad = grid.gradient(p)
    assert grad.shape == (10, 20, 3) and not grad.requires_grad
    # gradient of the interpolant of a function with curvature 1/r: error O(h / r)
    tol = 2 * float(grid.spacing.norm()) / 0.3
    torch.testing.assert_close(grad, direction.reshape(10, 20, 3), rtol=0, atol=tol)


def test_outside_grid_is_finite_continuous_and_increasing():
    grid = GridSDF.from_primitives(PRIMS_2D, LOWER_2D, UPPER_2D, (27, 13))
    # a ray leaving through the right face, and one leaving diagonally through a corner
    t = torch.linspace(0.0, 50.0, 201, **F64)[:, None]
    for start, direction in [((3.5, 0.3), (1.0, 0.0)), ((3.5, 2.0), (0.6, 0.8))]:
        start = torch.tensor(start, **F64)
        direction = torch.tensor(direction, **F64)
        d = grid(start + t * direction)
        assert bool(torch.isfinite(d).all())
        assert bool((d.diff() > 0).all())
        # closed form: value at the clamped point (= start) plus the distance travelled
        torch.testing.assert_close(d, grid(start) + t[:, 0], rtol=0, atol=1e-10)
    # continuity across the face
    face = torch.tensor([[3.5, 0.3]], **F64)
    inward = grid(face - torch.tensor([1e-7, 0.0], **F64))
    outward = grid(face + torch.tensor([1e-7, 0.0], **F64))
    torch.testing.assert_close(inward, outward, rtol=0, atol=1e-6)
    far = grid(torch.tensor([[1e12, -1e12], [-1e100, 0.0]], **F64))
    assert bool(torch.isfinite(far).all()) and bool((far > 1e11).all())


def test_dtype_device_and_batch_shapes():
    grid64 = GridSDF.from_primitives(PRIMS_3D, LOWER_3D, UPPER_3D, (10, 8, 6))
    grid32 = grid64.to(torch.float32)
    assert grid32.values.dtype == torch.float32 and grid32.spacing.dtype == torch.float32
    assert grid32.dim == 3 and grid32.resolution == (10, 8, 6)
    p = _uniform(torch.Generator().manual_seed(6), 60, LOWER_3D, UPPER_3D).reshape(3, 4, 5, 3)
    d64 = grid64(p)
    assert d64.shape == (3, 4, 5) and d64.dtype == torch.float64
    # a float32 grid queried with float64 points answers in float64
    d32 = grid32(p)
    assert d32.dtype == torch.float64
    torch.testing.assert_close(d32, d64, rtol=0, atol=1e-5)
    assert grid64(p.float()).dtype == torch.float32
    g32 = GridSDF.from_primitives(PRIMS_3D, LOWER_3D, UPPER_3D, (10, 8, 6), dtype=torch.float32)
    assert g32.values.dtype == torch.float32
    torch.testing.assert_close(g32.values, grid64.values.float(), rtol=0, atol=1e-6)


def test_padding_enlarges_bounds():
    with pytest.warns(UserWarning, match="extends beyond the grid"):  # PRIMS_2D stick out
        grid = GridSDF.from_primitives(PRIMS_2D, (-1.0, 0.0), (1.0, 1.0), (5, 3), padding=0.5)
    torch.testing.assert_close(grid.lower, torch.tensor([-1.5, -0.5], **F64), rtol=0, atol=0)
    torch.testing.assert_close(grid.upper, torch.tensor([1.5, 1.5], **F64), rtol=0, atol=0)
    torch.testing.assert_close(grid.spacing, torch.tensor([0.75, 1.0], **F64), rtol=0, atol=1e-15)
    with pytest.warns(UserWarning, match="extends beyond the grid"):
        grid = GridSDF.from_primitives(PRIMS_2D, (-1.0, 0.0), (1.0, 1.0), 4, padding=(0.0, 1.0))
    torch.testing.assert_close(grid.lower, torch.tensor([-1.0, -1.0], **F64), rtol=0, atol=0)
    assert grid.values.shape == (4, 4)


def test_an_obstacle_outside_the_grid_is_named_because_its_inside_reads_as_free():
    far = Sphere((20.0, 0.0), 3.0)
    with pytest.warns(UserWarning, match=r"obstacle 0 .* extends beyond the grid"):
        grid = GridSDF.from_primitives([far], (-5.0, -5.0), (5.0, 5.0), 32)
    assert float(grid(torch.tensor([[20.0, 0.0]], **F64))) > 0  # what the warning is about
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # inside the box: no warning
        GridSDF.from_primitives([Sphere((0.0, 0.0), 3.0)], (-5.0, -5.0), (5.0, 5.0), 32)


def test_empty_primitives_grid_is_far():
    grid = GridSDF.from_primitives([], (0.0, 0.0, 0.0), (1.0, 2.0, 3.0), (3, 4, 5))
    p = torch.tensor([[0.5, 0.5, 0.5], [10.0, -3.0, 2.0]], **F64)
    d = grid(p)
    assert bool(torch.isfinite(d).all()) and bool((d >= 1e6).all())


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(resolution=1), "resolution"),
        (dict(resolution=(5, 1)), "resolution"),
        (dict(resolution=(5, 5, 5)), "resolution"),
        (dict(resolution=2.5), "resolution"),
        (dict(upper=(1.0, -1.0)), "lower < upper"),
        (dict(upper=(1.0, float("inf"))), "finite"),
        (dict(padding=-0.1), "padding"),
    ],
)
def test_from_primitives_rejects_bad_arguments(kwargs, match):
    args = dict(primitives=PRIMS_2D, lower=(0.0, 0.0), upper=(1.0, 1.0), resolution=5)
    args.update(kwargs)
    with pytest.raises(UserInputError, match=match):
        GridSDF.from_primitives(**args)


def test_constructor_rejects_bad_values():
    with pytest.raises(UserInputError, match="NaN"):
        GridSDF(torch.tensor([[0.0, math.nan], [1.0, 1.0]]), (0.0, 0.0), (1.0, 1.0))
    with pytest.raises(UserInputError, match="shape"):
        GridSDF(torch.zeros(4), (0.0,), (1.0,))
    with pytest.raises(UserInputError, match="2 grid points"):
        GridSDF(torch.zeros(1, 4), (0.0, 0.0), (1.0, 1.0))
    with pytest.raises(UserInputError, match="3 entries"):
        GridSDF(torch.zeros(2, 2, 2), (0.0, 0.0), (1.0, 1.0, 1.0))
    grid = GridSDF(torch.zeros(2, 2), (0.0, 0.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="2-D"):
        grid(torch.zeros(3, 3))
    # a NaN query raises instead of reaching grid_sample (which can crash the process)
    for bad in (math.nan, math.inf):
        with pytest.raises(FloatingPointError, match="NaN or inf"):
            grid(torch.tensor([[0.5, bad]]))
