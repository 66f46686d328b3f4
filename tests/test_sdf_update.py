"""Incremental point-cloud distance fields (scene/sdf_update.py): the local update equals a
full rebuild clamped to the truncation, the truncation leaves eq.-3.2 rewards unchanged,
and the background scanner sees what the synthetic camera sees."""

import math

import numpy as np
import pytest
import torch
from scipy.ndimage import distance_transform_edt
from torch.testing import assert_close

import torch_demoopt.scene.sdf_update as su
from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import Box, Sphere
from torch_demoopt.scene.depth_camera import PinholeCamera, synthetic_scan
from torch_demoopt.scene.point_cloud import point_cloud_sdf
from torch_demoopt.scene.sdf_update import (
    BackgroundScanner,
    IncrementalPointCloudSDF,
    required_truncation,
    truncated_signed_distance,
)

F64 = torch.float64
# anisotropic grid (catches (x, y, z) vs (Z, Y, X) mix-ups): spacing 20.5 x 18.2 x 18.5 mm
LO, HI, RES = (0.0, 0.0, 0.0), (0.8, 0.6, 0.5), (40, 34, 28)
TAU = 0.06  # ~3 voxels: the updated region stays well below the rebuild threshold


# ---------------------------------------------------------------------------- clouds
def table(z: float = 0.06) -> torch.Tensor:
    """(P, 3) points of a horizontal plane over the whole grid, 5 mm apart."""
    x, y = torch.meshgrid(
        torch.arange(0.0, 0.8, 0.005, dtype=F64), torch.arange(0.0, 0.6, 0.005, dtype=F64),
        indexing="ij",
    )  # fmt: skip
    return torch.stack([x.reshape(-1), y.reshape(-1), torch.full((x.numel(),), z, dtype=F64)], 1)


def sphere(center, radius: float, n: int = 4000) -> torch.Tensor:
    """(n, 3) points on a sphere surface (Fibonacci lattice, ~3 mm apart for r = 0.08)."""
    i = torch.arange(n, dtype=F64) + 0.5
    phi = torch.acos(1 - 2 * i / n)
    theta = math.pi * (1 + 5**0.5) * i
    d = torch.stack([phi.sin() * theta.cos(), phi.sin() * theta.sin(), phi.cos()], 1)
    return torch.tensor(center, dtype=F64) + radius * d


def box(center, size, step: float = 0.004) -> torch.Tensor:
    """Points on the six faces of an axis-aligned box, `step` apart."""
    c, h = torch.tensor(center, dtype=F64), torch.tensor(size, dtype=F64) / 2
    faces = []
    for a in range(3):
        b, e = [k for k in range(3) if k != a]
        u = torch.arange(-h[b], h[b] + 1e-9, step, dtype=F64)
        v = torch.arange(-h[e], h[e] + 1e-9, step, dtype=F64)
        uu, vv = torch.meshgrid(u, v, indexing="ij")
        for sign in (-1.0, 1.0):
            p = torch.zeros(uu.numel(), 3, dtype=F64)
            p[:, a], p[:, b], p[:, e] = sign * h[a], uu.reshape(-1), vv.reshape(-1)
            faces.append(p + c)
    return torch.cat(faces)


def reference(points, fill="columns", tau=TAU, dtype=F64):
    """Independent full rebuild: point_cloud_sdf (scipy EDTs) clamped to +-tau."""
    return point_cloud_sdf(points, LO, HI, RES, fill=fill, dtype=dtype).values.clamp(-tau, tau)


def make(points, **kw):
    kw.setdefault("truncation", TAU)
    return IncrementalPointCloudSDF(points, LO, HI, RES, **kw)


# ------------------------------------------------------------------ the windowed transform
@pytest.mark.parametrize("tau", [0.03, 0.07, 0.5])
def test_truncated_transform_equals_clamped_scipy_edt(tau):
    rng = np.random.default_rng(0)
    occ = rng.random((19, 27, 23)) < 0.03
    occ[12:17, 3:20, 5:9] = True  # a solid block: deep inside vertices too
    spacing = (0.011, 0.017, 0.013)  # (x, y, z)
    sampling = (spacing[2], spacing[1], spacing[0])
    outside = distance_transform_edt(~occ, sampling=sampling)
    inside = distance_transform_edt(occ, sampling=sampling)
    want = np.clip(np.where(occ, min(spacing) - inside, outside), -tau, tau)
    got = truncated_signed_distance(occ, spacing, tau)
    assert got.shape == occ.shape and got.dtype == np.float64
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_truncated_transform_of_a_full_grid_and_bad_grids():
    full = np.ones((6, 7, 8), dtype=bool)
    assert_close(
        torch.from_numpy(truncated_signed_distance(full, (0.1, 0.1, 0.1), 0.25)),
        torch.full((6, 7, 8), -0.25, dtype=F64),
        rtol=0,
        atol=0,
    )
    with pytest.raises(UserInputError, match="empty"):
        truncated_signed_distance(np.zeros((4, 4, 4), bool), (0.1, 0.1, 0.1), 0.2)
    with pytest.raises(UserInputError, match="truncation"):
        truncated_signed_distance(full, (0.1, 0.1, 0.1), 0.0)


# ------------------------------------------------------------------ incremental = rebuild
@pytest.mark.parametrize("fill", ["columns", "none", "holes"])
def test_moving_sphere_matches_full_rebuild(fill):
    base = table()
    cloud = torch.cat([base, sphere((0.3, 0.3, 0.25), 0.08)])
    inc = make(cloud, fill=fill)
    assert_close(inc.sdf.values, reference(cloud, fill), rtol=0, atol=1e-12)
    for shift in [(0.06, 0.0, 0.0), (0.06, 0.05, 0.0), (0.06, 0.05, -0.04)]:  # ~3 voxels each
        cloud = torch.cat([base, sphere((0.3 + shift[0], 0.3 + shift[1], 0.25 + shift[2]), 0.08)])
        before = inc.sdf
        up = inc.update(cloud)
        assert up.changed and not up.full_rebuild
        assert 0 < up.region_voxels < 0.5 * math.prod(RES)  # the local path ran
        assert up.sdf is inc.sdf and up.sdf is not before
        assert_close(inc.sdf.values, reference(cloud, fill), rtol=0, atol=1e-12)


def test_moving_box_matches_full_rebuild_and_region_is_reported():
    base = table()
    cloud = torch.cat([base, box((0.2, 0.25, 0.15), (0.12, 0.1, 0.16))])
    inc = make(cloud)
    old_values = inc.sdf.values.clone()
    cloud = torch.cat([base, box((0.24, 0.25, 0.15), (0.12, 0.1, 0.16))])  # +2 voxels in x
    up = inc.update(cloud)
    assert up.changed and not up.full_rebuild
    assert_close(inc.sdf.values, reference(cloud), rtol=0, atol=1e-12)
    # outside the reported region nothing changed; the region's world box matches its indices
    (z0, z1), (y0, y1), (x0, x1) = up.region
    keep = torch.ones(RES[::-1], dtype=torch.bool)
    keep[z0:z1, y0:y1, x0:x1] = False
    assert torch.equal(inc.sdf.values[keep], old_values[keep])
    sp = inc.spacing
    assert_close(
        torch.tensor(up.region_lower), torch.tensor([x0 * sp[0], y0 * sp[1], z0 * sp[2]]),
        rtol=0, atol=1e-12,
    )  # fmt: skip
    assert up.region_voxels == (z1 - z0) * (y1 - y0) * (x1 - x0)
    assert up.changed_voxels == int(np.count_nonzero(inc.occupancy ^ (old_values <= 0).numpy()))


def test_adding_and_removing_an_obstacle():
    base = table()
    inc = make(base)
    empty = inc.sdf.values.clone()
    with_ball = torch.cat([base, sphere((0.5, 0.2, 0.3), 0.07)])
    up = inc.update(with_ball)
    assert up.changed and not up.full_rebuild
    assert_close(inc.sdf.values, reference(with_ball), rtol=0, atol=1e-12)
    up = inc.update(base)  # removed again
    assert up.changed and not up.full_rebuild
    assert_close(inc.sdf.values, reference(base), rtol=0, atol=1e-12)
    assert_close(inc.sdf.values, empty, rtol=0, atol=0)


def test_float32_field_matches_float32_rebuild():
    base = table()
    inc = make(torch.cat([base, sphere((0.3, 0.3, 0.25), 0.08)]), dtype=torch.float32)
    for x in (0.36, 0.42, 0.38):  # float32 arithmetic in the update: equal to float32 rounding
        cloud = torch.cat([base, sphere((x, 0.3, 0.25), 0.08)])
        assert not inc.update(cloud).full_rebuild
        assert inc.sdf.dtype == torch.float32
        assert_close(inc.sdf.values, reference(cloud, dtype=torch.float32), rtol=0, atol=1e-7)


def test_unchanged_cloud_returns_the_same_grid_without_recomputing(monkeypatch):
    cloud = torch.cat([table(), sphere((0.3, 0.3, 0.25), 0.08)])
    inc = make(cloud)
    before = inc.sdf

    def fail(*args, **kwargs):
        raise AssertionError("the distance transform ran for an unchanged cloud")

    monkeypatch.setattr(su, "_windowed_tsdf", fail)
    monkeypatch.setattr(su, "truncated_signed_distance", fail)
    for same in (cloud, cloud.flip(0), cloud + 1e-5):  # same vertices, any order, tiny jitter
        up = inc.update(same)
        assert not up.changed and not up.full_rebuild
        assert up.sdf is before and inc.sdf is before
        assert up.region is None and up.region_voxels == 0 and up.changed_voxels == 0


def test_large_change_falls_back_to_a_full_rebuild():
    base = table()
    inc = make(torch.cat([base, sphere((0.15, 0.12, 0.3), 0.08)]))
    cloud = torch.cat([base, sphere((0.65, 0.48, 0.3), 0.08)])  # across the grid
    up = inc.update(cloud)
    assert up.changed and up.full_rebuild
    assert up.region == ((0, RES[2]), (0, RES[1]), (0, RES[0]))
    assert up.region_voxels == math.prod(RES)
    assert_close(inc.sdf.values, reference(cloud), rtol=0, atol=1e-12)
    # a small change with a tiny threshold rebuilds as well; `rebuild` always does
    inc = make(torch.cat([base, sphere((0.3, 0.3, 0.25), 0.08)]), rebuild_fraction=0.01)
    cloud = torch.cat([base, sphere((0.34, 0.3, 0.25), 0.08)])
    assert inc.update(cloud).full_rebuild
    assert_close(inc.sdf.values, reference(cloud), rtol=0, atol=1e-12)
    up = inc.rebuild(cloud)
    assert up.full_rebuild and not up.changed
    assert_close(inc.sdf.values, reference(cloud), rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- truncation & reward
def test_truncation_at_required_value_leaves_rewards_and_gradients_unchanged():
    eps = 0.02
    cloud = torch.cat([table(), sphere((0.3, 0.3, 0.25), 0.08), box((0.6, 0.2, 0.2), (0.1,) * 3)])
    full = point_cloud_sdf(cloud, LO, HI, RES)
    diag = float(full.spacing.norm())
    tau = required_truncation(eps, full.spacing.tolist())
    assert tau == pytest.approx(eps + diag)
    inc = make(cloud, truncation=tau)
    inc.check_safety_radius(eps)
    assert float(inc.sdf.values.max()) == pytest.approx(tau)  # the clamp is active
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4000, 1, 3, generator=g, dtype=F64) * 1.1 - 0.05  # some outside the box
    x = (x * torch.tensor(HI, dtype=F64)).requires_grad_(True)
    want, got = ObstacleReward(full, eps)(x), ObstacleReward(inc.sdf, eps)(x)
    (gw,) = torch.autograd.grad(want.sum(), x)
    (gg,) = torch.autograd.grad(got.sum(), x)
    # identical wherever the penetration (read at the nearest point of the grid box) is
    # shallower than truncation - cell diagonal ...
    lo, hi = torch.tensor(LO, dtype=F64), torch.tensor(HI, dtype=F64)
    d = full(torch.maximum(torch.minimum(x.detach(), hi), lo))[:, 0]
    ok = d > -(tau - diag)
    assert bool((want[ok] < 0).any()) and bool((want[ok] == 0).any())  # both regimes sampled
    assert_close(got[ok], want[ok], rtol=0, atol=1e-12)
    assert_close(gg[ok], gw[ok], rtol=0, atol=1e-9)
    # ... deeper inside (here: the filled space under the table) the penalty is capped
    assert int((~ok).sum()) > 0
    # (no more negative than the full penalty, up to float rounding: the same values can
    # differ in their last bits on some machines)
    assert bool((got[~ok] >= want[~ok] - 1e-12 * want[~ok].abs().clamp_min(1.0)).all())
    assert float(got.detach().min()) >= -100.0 * (eps + tau) / eps - 1e-9
    # a truncation below eps + r + diagonal is refused when checked
    with pytest.raises(UserInputError, match="truncation"):
        inc.check_safety_radius(eps, sphere_radius=0.01)
    assert required_truncation(eps, (0.3, 0.4, 1.2), 0.05) == pytest.approx(eps + 0.05 + 1.3)


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("points", "match"),
    [
        (torch.zeros(5, 2), r"\(P, 3\)"),
        (torch.zeros(3), r"\(P, 3\)"),
        (torch.zeros(0, 3), "no points"),
        (torch.tensor([[0.1, 0.1, 0.1], [math.nan, 0.2, 0.2]]), "point 1 .*non-finite"),
        (torch.tensor([[0.1, 0.1, math.inf]]), "point 0 .*non-finite"),
        (torch.full((4, 3), 5.0), "none of the 4 points"),
        ([["a", "b", "c"]], "numbers"),
    ],
)
def test_bad_points_raise_and_leave_the_field(points, match):
    inc = make(table())
    before = inc.sdf
    with pytest.raises(UserInputError, match=match) as err:
        inc.update(points)
    assert "IncrementalPointCloudSDF.update" in str(err.value)
    assert inc.sdf is before
    with pytest.raises(UserInputError, match=match):
        make(points)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"truncation": 0.0}, "truncation"),
        ({"truncation": math.nan}, "truncation"),
        ({"rebuild_fraction": 1.5}, "rebuild_fraction"),
        ({"rebuild_fraction": -0.1}, "rebuild_fraction"),
        ({"fill": "solid"}, "fill"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(UserInputError, match=match):
        make(table(), **kwargs)
    with pytest.raises(UserInputError, match="lower < upper"):
        IncrementalPointCloudSDF(table(), HI, LO, RES)


# ------------------------------------------------------------------------ the scanner
def sorted_rows(p: torch.Tensor) -> np.ndarray:
    a = p.numpy()
    return a[np.lexsort(a.T[::-1])]


STATIC = [Box((0.0, 0.25, -0.02), (0.9, 0.8, 0.04)), Box((0.1, 0.5, 0.04), (0.1, 0.1, 0.08))]
CAM = PinholeCamera(width=48, height=36)


def test_scanner_without_memory_sees_what_the_camera_sees():
    ball = Sphere((0.0, 0.3, 0.2), 0.08)
    sc = BackgroundScanner(STATIC, CAM, remember_background=False)
    got = sc.scan([ball])
    want = synthetic_scan([*STATIC, ball], CAM)
    assert got.shape == want.shape
    np.testing.assert_allclose(sorted_rows(got), sorted_rows(want), rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        sorted_rows(sc.scan([])), sorted_rows(synthetic_scan(STATIC, CAM)), rtol=0, atol=1e-12
    )


def test_scanner_with_memory_keeps_the_background_and_adds_the_moving_points():
    ball = Sphere((0.0, 0.3, 0.2), 0.08)
    sc = BackgroundScanner(STATIC, CAM, torch.Generator().manual_seed(0))
    bg = sc.background
    assert_close(sc.scan([]), bg, rtol=0, atol=0)  # frozen background noise
    assert_close(sc.scan([Sphere((5.0, 5.0, 5.0), 0.1)]), bg, rtol=0, atol=0)  # out of view
    got = sc.scan([ball], torch.Generator().manual_seed(1))
    assert_close(got[: len(bg)], bg, rtol=0, atol=0)
    moving = got[len(bg) :]
    # one moving point per pixel where the camera sees the ball; all on the ball up to noise
    seen = synthetic_scan([*STATIC, ball], CAM)
    assert len(moving) == int((ball.sdf(seen).abs() < 1e-9).sum()) > 0
    assert float(ball.sdf(moving).abs().max()) < 0.01
