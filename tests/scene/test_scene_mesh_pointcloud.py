"""Scene geometry from files: mesh SDF (trimesh), point-cloud SDF, the synthetic depth camera,
and clear errors for bad scene files."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import Box, Sphere
from torch_demoopt.scene.depth_camera import PinholeCamera, render_depth, synthetic_scan
from torch_demoopt.scene.mesh_sdf import load_mesh, mesh_sdf, mesh_sdf_from_file
from torch_demoopt.scene.point_cloud import (
    load_point_cloud,
    occupancy_grid,
    point_cloud_sdf,
    point_cloud_sdf_from_file,
    save_point_cloud,
)

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("rtree")
F64 = torch.float64


def vertices(sdf):
    """(Z, Y, X, 3) world positions of the grid vertices."""
    axes = [
        torch.linspace(float(sdf.lower[a]), float(sdf.upper[a]), n, dtype=F64)
        for a, n in enumerate(sdf.resolution)
    ]
    z, y, x = torch.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return torch.stack([x, y, z], dim=-1)


# ------------------------------------------------------------------------------ meshes
@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply"])
def test_mesh_sdf_of_a_box_matches_the_analytic_box(tmp_path, suffix):
    mesh = trimesh.creation.box(extents=(0.3, 0.2, 0.1))
    mesh.apply_translation((0.05, -0.02, 0.01))
    path = tmp_path / f"box{suffix}"
    mesh.export(path)
    # anisotropic grid: catches (x, y, z) vs (Z, Y, X) mix-ups
    sdf = mesh_sdf_from_file(path, (-0.25, -0.2, -0.15), (0.35, 0.2, 0.15), (31, 21, 17))
    assert sdf.values.shape == (17, 21, 31)
    truth = Box((0.05, -0.02, 0.01), (0.3, 0.2, 0.1)).sdf(vertices(sdf))
    near = truth.abs() <= 0.03  # the exact band (two voxels) and a little more
    # exact up to the file's float32 vertices
    assert_close(sdf.values[near], truth[near], rtol=0, atol=1e-6)
    diag = float(sdf.spacing.norm())
    assert float((sdf.values - truth).abs().max()) <= diag  # far field: within a voxel diagonal
    off = truth.abs() > 1e-6  # vertices on the surface may take either sign
    assert torch.equal(sdf.values[off] < 0, truth[off] < 0)


def test_mesh_sdf_of_an_icosphere_matches_the_sphere(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    path = tmp_path / "ball.stl"
    mesh.export(path)
    sdf = mesh_sdf(load_mesh(path), (-0.16, -0.15, -0.14), (0.16, 0.15, 0.14), (17, 15, 13))
    truth = Sphere((0.0, 0.0, 0.0), 0.1).sdf(vertices(sdf))
    # the facets lie inside the sphere by at most r (1 - cos(edge angle / 2)) ~ 0.5 mm
    near = truth.abs() <= 0.03
    assert_close(sdf.values[near], truth[near], rtol=0, atol=1.5e-3)
    assert float((sdf.values - truth).abs().max()) <= float(sdf.spacing.norm()) + 1.5e-3
    # inside negative, outside positive; interpolation between vertices agrees too
    q = torch.tensor([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.13]], dtype=F64)
    assert (sdf(q)[:2] < 0).all() and sdf(q)[2] > 0
    assert_close(sdf(q[1:2]), torch.tensor([-0.05], dtype=F64), rtol=0, atol=4e-3)


def test_mesh_scale_is_applied(tmp_path):
    mesh = trimesh.creation.box(extents=(300.0, 200.0, 100.0))  # mm
    path = tmp_path / "box_mm.stl"
    mesh.export(path)
    sdf = mesh_sdf_from_file(path, (-0.3,) * 3, (0.3,) * 3, 13, scale=0.001)
    assert_close(
        sdf(torch.tensor([[0.0, 0.0, 0.2]], dtype=F64)),
        torch.tensor([0.15], dtype=F64),
        rtol=0,
        atol=1e-9,
    )


def test_mesh_sdf_is_cached_per_file(tmp_path):
    path = tmp_path / "b.stl"
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(path)
    a = mesh_sdf_from_file(path, (-0.2,) * 3, (0.2,) * 3, 9)
    assert mesh_sdf_from_file(path, (-0.2,) * 3, (0.2,) * 3, 9) is a
    assert mesh_sdf_from_file(path, (-0.2,) * 3, (0.2,) * 3, 11) is not a


def test_bad_mesh_files(tmp_path):
    with pytest.raises(UserInputError, match="not found"):
        load_mesh(tmp_path / "missing.stl")
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(UserInputError, match="empty"):
        load_mesh(empty)
    with pytest.raises(UserInputError, match="unsupported mesh format"):
        p = tmp_path / "m.step"
        p.write_text("x")
        load_mesh(p)
    garbage = tmp_path / "garbage.obj"
    garbage.write_text("this is not a mesh\n")
    with pytest.raises(UserInputError, match="garbage.obj"):
        load_mesh(garbage)
    open_mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    open_mesh.update_faces(np.arange(len(open_mesh.faces)) != 0)  # drop one triangle
    path = tmp_path / "open.ply"
    open_mesh.export(path)
    with pytest.raises(UserInputError, match="not watertight"):
        load_mesh(path)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(UserInputError, match="nan.obj"):
        load_mesh(nan)


# ------------------------------------------------------------------------- point clouds
def box_surface(center, size, n, generator):
    """n points uniformly on the surface of an axis-aligned box (area-weighted faces)."""
    c, s = torch.tensor(center, dtype=F64), torch.tensor(size, dtype=F64)
    areas = torch.tensor([s[1] * s[2], s[0] * s[2], s[0] * s[1]] * 2)
    face = torch.multinomial(areas / areas.sum(), n, replacement=True, generator=generator)
    u = torch.rand(n, 3, generator=generator, dtype=F64) - 0.5
    axis, side = face % 3, torch.where(face < 3, -0.5, 0.5).to(F64)
    u[torch.arange(n), axis] = side
    return c + u * s


@pytest.mark.parametrize("fill", ["holes", "columns"])
def test_point_cloud_sdf_sign_and_distance_of_a_box(fill):
    g = torch.Generator().manual_seed(0)
    center, size = (0.02, -0.01, 0.0), (0.24, 0.16, 0.12)
    pts = box_surface(center, size, 60000, g)
    # columns fill down to the grid bottom: put the box on the bottom for that case
    lower = (-0.2, -0.15, -0.06 if fill == "columns" else -0.12)
    sdf = point_cloud_sdf(pts, lower, (0.2, 0.15, 0.12), (41, 31, 19), fill=fill)
    truth = Box(center, size)
    h = float(sdf.spacing.max())
    inside = torch.tensor([[0.02, -0.01, 0.0], [0.1, 0.05, 0.03]], dtype=F64)
    outside = torch.tensor([[0.19, 0.0, 0.0], [0.0, 0.14, 0.0], [0.0, 0.0, 0.11]], dtype=F64)
    assert (sdf(inside) < 0).all()
    assert (sdf(outside) > 0).all()
    assert_close(sdf(outside), truth.sdf(outside), rtol=0, atol=h)
    v = vertices(sdf)
    t = truth.sdf(v)
    # the grid's bottom layer has no free vertex below it: leave it out of the comparison
    above = v[..., 2] > lower[2] + 1e-9
    clear = (t.abs() > 1.5 * h) & above  # away from the surface
    assert torch.equal(sdf.values[clear] < 0, t[clear] < 0)
    # magnitudes within a voxel near the surface; with columns only outside, since inside the
    # box resting on the grid bottom the bottom face is no surface (nothing free below it)
    check = (t.abs() < 0.05) & above & ((t >= 0) | (fill == "holes"))
    assert float((sdf.values - t)[check].abs().max()) <= h


def test_point_cloud_on_an_anisotropic_grid_keeps_the_axes_apart():
    pts = torch.tensor([[0.3, -0.2, 0.1]], dtype=F64)
    occ = occupancy_grid(pts, (0.0, -0.4, 0.0), (0.6, 0.0, 0.2), (7, 5, 3), fill="none")
    assert occ.shape == (3, 5, 7)
    assert list(zip(*np.nonzero(occ), strict=True)) == [(1, 2, 3)]  # (z, y, x) indices
    sdf = point_cloud_sdf(pts, (0.0, -0.4, 0.0), (0.6, 0.0, 0.2), (7, 5, 3), fill="none")
    far = torch.tensor([[0.0, 0.0, 0.0]], dtype=F64)
    assert_close(sdf(far), torch.tensor([math.sqrt(0.3**2 + 0.2**2 + 0.1**2)], dtype=F64))


def test_columns_fill_everything_below_a_table_and_clamps_tall_points():
    xy = torch.cartesian_prod(torch.linspace(-0.2, 0.2, 41), torch.linspace(-0.2, 0.2, 41))
    table = torch.cat([xy, torch.zeros(len(xy), 1)], 1).double()
    tall = torch.tensor([[0.0, 0.0, 5.0]], dtype=F64)  # above the grid: clamped to the top
    occ = occupancy_grid(torch.cat([table, tall]), (-0.2, -0.2, -0.1), (0.2, 0.2, 0.3), 9)
    assert occ[:3].all() and not occ[3:, 0, 0].any()  # z <= 0 occupied, above free
    assert occ[:, 4, 4].all()  # the tall point's column is solid up to the top


def test_point_cloud_files_round_trip_and_cache(tmp_path):
    g = torch.Generator().manual_seed(1)
    pts = torch.rand(500, 3, generator=g, dtype=F64)
    for suffix, tol in ((".npy", 0.0), (".ply", 1e-7), (".pcd", 1e-5)):
        path = save_point_cloud(tmp_path / f"c{suffix}", pts)
        assert_close(load_point_cloud(path), pts, rtol=tol, atol=tol)
    a = point_cloud_sdf_from_file(tmp_path / "c.npy", (0, 0, 0), (1, 1, 1), 9, fill="none")
    assert point_cloud_sdf_from_file(tmp_path / "c.npy", (0, 0, 0), (1, 1, 1), 9, fill="none") is a
    assert_close(load_point_cloud(tmp_path / "c.npy", scale=2.0), 2 * pts)


def test_binary_pcd_is_read(tmp_path):
    pts = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], dtype="<f4")
    rgb = np.array([7, 8], dtype="<u4")
    rec = np.empty(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["x"], rec["y"], rec["z"], rec["rgb"] = pts[:, 0], pts[:, 1], pts[:, 2], rgb
    head = (
        "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n"
    )
    path = tmp_path / "b.pcd"
    path.write_bytes(head.encode() + rec.tobytes())
    assert_close(load_point_cloud(path), torch.from_numpy(pts.astype(np.float64)))


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("missing.ply", None, "not found"),
        ("empty.npy", b"", "empty"),
        ("flat.npy", np.zeros((5, 2)), r"shape \(P, 3\)"),
        ("none.npy", np.zeros((0, 3)), "no points"),
        ("nan.npy", np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 2.0]]), "point 1 is"),
        (
            "inf.pcd",
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n0 0 0\n1 inf 0\n",
            "non-finite",
        ),
        (
            "short.pcd",
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 3\nDATA ascii\n0 0 0\n",
            "3 points",
        ),
        (
            "noxyz.pcd",
            "FIELDS a b\nSIZE 4 4\nTYPE F F\nPOINTS 1\nDATA ascii\n0 0\n",
            "lack x, y and z",
        ),
        (
            "zip.pcd",
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n",
            "not supported",
        ),
        (
            "bad.ply",
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n",
            "bad.ply",
        ),
        ("cloud.xyz", "0 0 0\n", "unsupported point-cloud format"),
    ],
)
def test_bad_point_cloud_files(tmp_path, name, content, match):
    path = tmp_path / name
    if isinstance(content, np.ndarray):
        np.save(path, content)
        path = path.with_suffix(".npy") if path.suffix != ".npy" else path
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(UserInputError, match=match):
        load_point_cloud(path)


def test_cloud_outside_the_grid_and_bad_fill():
    pts = torch.tensor([[5.0, 5.0, 5.0]], dtype=F64)
    with pytest.raises(UserInputError, match="none of the 1 points lies inside the grid"):
        point_cloud_sdf(pts, (0, 0, 0), (1, 1, 1), 5)
    with pytest.raises(UserInputError, match="scene.fill"):
        point_cloud_sdf(pts, (0, 0, 0), (1, 1, 1), 5, fill="magic")


# ------------------------------------------------------------------------ depth camera
def test_depth_camera_sees_a_table_at_the_right_depth():
    table = Box((0.0, 0.0, -0.02), (2.0, 2.0, 0.04))
    cam = PinholeCamera(
        position=(0.0, 0.0, 1.0),
        target=(0.0, 0.0, 0.0),
        up=(0.0, 1.0, 0.0),
        width=8,
        height=6,
        fov_y=40.0,
    )
    depth = render_depth([table], cam)
    # looking straight down from 1 m: every pixel sees the table top at depth 1 m
    assert_close(depth, torch.ones(6, 8, dtype=F64), rtol=0, atol=1e-12)
    pts = synthetic_scan([table], cam)
    assert pts.shape == (48, 3)
    assert_close(pts[:, 2], torch.zeros(48, dtype=F64), rtol=0, atol=1e-12)
    # the footprint is the field of view: half height tan(20 deg) at 1 m, pixel centres
    half_h = math.tan(math.radians(20.0))
    assert_close(pts[:, 1].abs().max(), torch.tensor(half_h * 5 / 6, dtype=F64))


def test_depth_camera_occlusion_noise_and_points_on_surfaces():
    table = Box((0.0, 0.25, -0.02), (0.9, 0.8, 0.04))
    block = Box((0.0, 0.25, 0.1), (0.2, 0.2, 0.2))
    ball = Sphere((0.3, 0.1, 0.05), 0.05)
    cam = PinholeCamera(width=64, height=48)
    pts = synthetic_scan([table, block, ball], cam)
    d = torch.stack([p.sdf(pts) for p in (table, block, ball)]).amin(0)
    assert_close(d, torch.zeros_like(d), rtol=0, atol=1e-9)  # every point lies on a surface
    assert (pts[:, 2] > 0.19).any()  # the block's top is seen
    # nothing is seen inside the block's footprint below its top (occluded)
    under = (pts[:, 0].abs() < 0.09) & ((pts[:, 1] - 0.25).abs() < 0.09) & (pts[:, 2] < 0.19)
    assert not under.any()
    noisy = synthetic_scan([table, block, ball], cam, torch.Generator().manual_seed(0))
    assert noisy.shape == pts.shape
    err = (noisy - pts).norm(dim=1)
    assert 0 < float(err.mean()) < 0.02
    again = synthetic_scan([table, block, ball], cam, torch.Generator().manual_seed(0))
    assert torch.equal(noisy, again)


def test_camera_validation():
    with pytest.raises(UserInputError, match="parallel"):
        PinholeCamera(position=(0, 0, 1), target=(0, 0, 0), up=(0, 0, 1)).frame()
    with pytest.raises(UserInputError, match="fov_y"):
        PinholeCamera(fov_y=0.0)


def _depth_scan():
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "experiments" / "depth_scan.py"
    spec = importlib.util.spec_from_file_location("depth_scan", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_depth_camera_command_line_writes_a_cloud_of_a_scene_preset(tmp_path, capsys):
    preset = Path(__file__).resolve().parents[2] / "conf" / "scene" / "pick_place_b.yaml"
    out = tmp_path / "scan_b.ply"
    _depth_scan().main([str(preset), str(out), "--width", "40", "--height", "30"])
    pts = load_point_cloud(out)
    assert 0 < len(pts) <= 40 * 30 and "2 obstacles" in capsys.readouterr().out
    assert float(pts[:, 2].max()) == pytest.approx(0.34, abs=0.02)  # the wall's top is seen


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_in_memory_points_must_be_finite(bad):
    pts = torch.tensor([[0.0, 0.0, 0.0], [0.1, bad, 0.1]], dtype=torch.float64)
    with pytest.raises(UserInputError, match="point 1"):
        occupancy_grid(pts, (-0.2, -0.2, -0.1), (0.2, 0.2, 0.3), 9)


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing", "scene preset not found"),
        ("no_obstacles", "no `obstacles` list"),
        ("bad_suffix", ".txt"),
    ],
)
def test_depth_camera_command_line_reports_user_errors_in_one_line(tmp_path, capsys, case, message):
    preset = Path(__file__).resolve().parents[2] / "conf" / "scene" / "pick_place_b.yaml"
    out = tmp_path / "scan.ply"
    if case == "missing":
        preset = tmp_path / "nope.yaml"
    elif case == "no_obstacles":
        preset = tmp_path / "empty.yaml"
        preset.write_text("safety_radius: 0.05\n")
    else:
        out = tmp_path / "scan.txt"
    with pytest.raises(SystemExit) as exit_info:
        _depth_scan().main([str(preset), str(out), "--width", "20", "--height", "15"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err
    assert not out.exists()
