"""Cost of keeping a point-cloud distance field up to date for a moving obstacle (issue 7).

Scene: the pick-and-place table (conf/scene/pick_place_a.yaml: table top, grid box
[-0.5, 0.5] x [-0.2, 0.7] x [-0.06, 0.6] m), the five delivery boxes (0.1 x 0.1 x 0.08 m,
centres on y = 0.5 at x = -0.24 .. 0.24, tops at z = 0.08 as in conf/task/pick_place.yaml)
and the ball (r = 0.03 m at the origin), all static; a sphere obstacle of r = 0.05 m at
y = 0.25, z = 0.25 (where the demonstrations cross the table centre) moving along x from
-0.30 to +0.30 m by 2 cm per step (30 updates).

Clouds: the synthetic depth camera (scene/depth_camera.py, default 640 x 480 camera) through
`BackgroundScanner`: the static scene is scanned once with depth noise (frozen background),
each step adds the moving sphere's pixels with fresh noise. Also measured: a fresh noisy
`synthetic_scan` of the whole scene per step (no background model), which changes surface
voxels all over the table.

Measured per grid resolution (64^3, 96^3, 128^3) and truncation (0.05, 0.1, 0.15 m; and
0.1 m with a float32 field, whose update runs in float32):
`point_cloud_sdf` (scipy EDTs, untruncated), the full truncated rebuild
(`IncrementalPointCloudSDF.rebuild`), incremental updates (`update`: occupancy of the new
cloud included) median / max over the 30 steps, the recomputed region, and the largest
|difference| to `point_cloud_sdf` clamped to +-truncation over all steps. Single-threaded
torch. Run from the repo root: ``.venv/bin/python benchmarks/sdf_update.py`` (~2 min).
Writes benchmarks/sdf_update.json and benchmarks/sdf_update.md.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, source_fingerprint
from omegaconf import OmegaConf

from torch_demoopt.scene.depth_camera import DEFAULT_CAMERA, synthetic_scan
from torch_demoopt.scene.point_cloud import point_cloud_sdf
from torch_demoopt.scene.primitives import Box, Sphere, primitive_from_dict
from torch_demoopt.scene.sdf_update import (
    BackgroundScanner,
    IncrementalPointCloudSDF,
    required_truncation,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESOLUTIONS = (64, 96, 128)
TRUNCATIONS = (0.05, 0.1, 0.15)
CONFIGS = [(t, torch.float64) for t in TRUNCATIONS] + [(0.1, torch.float32)]
STEPS = 31  # poses; 30 updates
RADIUS = 0.05
SAFETY_RADIUS = 0.03
KUKA_SPHERE = 0.08  # largest collision sphere of torch_demoopt/assets/kuka_iiwa14/spheres.yaml
NOISY_STEPS = 6


def scene():
    sc = OmegaConf.load(ROOT / "conf/scene/pick_place_a.yaml")
    static = [primitive_from_dict(d, 3, index=i) for i, d in enumerate(sc.obstacles)]
    static += [Box((x, 0.5, 0.04), (0.1, 0.1, 0.08)) for x in (-0.24, -0.12, 0.0, 0.12, 0.24)]
    static.append(Sphere((0.0, 0.0, 0.03), 0.03))
    return static, list(sc.grid_lower), list(sc.grid_upper)


def mover(k: int) -> Sphere:
    return Sphere((-0.30 + 0.02 * k, 0.25, 0.25), RADIUS)


def median_time(fn, n: int = 3) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    torch.set_num_threads(1)
    static, lo, hi = scene()
    cam = DEFAULT_CAMERA
    t0 = time.perf_counter()
    scanner = BackgroundScanner(static, cam, torch.Generator().manual_seed(0))
    t_background = time.perf_counter() - t0
    noise = torch.Generator().manual_seed(1)
    clouds, t_scan = [], []
    for k in range(STEPS):
        t0 = time.perf_counter()
        clouds.append(scanner.scan([mover(k)], noise))
        t_scan.append(time.perf_counter() - t0)
    g = torch.Generator().manual_seed(2)
    t_full_scan = median_time(lambda: synthetic_scan([*static, mover(0)], cam, g))
    scans = {
        "camera": f"{cam.width}x{cam.height}",
        "points": len(clouds[0]),
        "background_scan_ms": 1e3 * t_background,
        "step_scan_ms_median": 1e3 * statistics.median(t_scan[1:]),
        "step_scan_ms_max": 1e3 * max(t_scan[1:]),
        "synthetic_scan_ms_median": 1e3 * t_full_scan,
    }
    print(scans)

    rows, noisy = [], []
    for res in RESOLUTIONS:
        t_scipy = median_time(lambda: point_cloud_sdf(clouds[0], lo, hi, res))  # noqa: B023
        refs = [point_cloud_sdf(c, lo, hi, res).values for c in clouds]
        most_negative = min(float(r.min()) for r in refs)
        for tau, dtype in CONFIGS:
            inc = IncrementalPointCloudSDF(clouds[0], lo, hi, res, truncation=tau, dtype=dtype)
            t_rebuild = median_time(lambda: inc.rebuild(clouds[0]))  # noqa: B023
            n = inc.occupancy.size
            t_up, region, changed, full, err = [], [], [], 0, 0.0
            for k in range(1, STEPS):
                up = inc.update(clouds[k])
                t_up.append(up.seconds)
                region.append(up.region_voxels / n)
                changed.append(up.changed_voxels)
                full += up.full_rebuild
                diff = up.sdf.values.double() - refs[k].clamp(-tau, tau)
                err = max(err, float(diff.abs().max()))
            sp = inc.spacing
            row = {
                "resolution": res,
                "truncation_m": tau,
                "dtype": str(dtype).removeprefix("torch."),
                "margin_voxels_xyz": list(inc.margin),
                "covers_task_space_reward": tau >= required_truncation(SAFETY_RADIUS, sp),
                "covers_kuka_arm_reward": tau
                >= required_truncation(SAFETY_RADIUS, sp, KUKA_SPHERE),
                "point_cloud_sdf_ms": 1e3 * t_scipy,
                "full_truncated_rebuild_ms": 1e3 * t_rebuild,
                "incremental_ms_median": 1e3 * statistics.median(t_up),
                "incremental_ms_max": 1e3 * max(t_up),
                "region_fraction_median": statistics.median(region),
                "region_fraction_max": max(region),
                "changed_voxels_median": statistics.median(changed),
                "full_rebuilds": full,
                "updates": STEPS - 1,
                "max_abs_diff_to_clamped_rebuild": err,
                "most_negative_untruncated_m": most_negative,
            }
            rows.append(row)
            print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})
        # no background model: a fresh noisy scan of the whole scene every step
        inc = IncrementalPointCloudSDF(
            synthetic_scan([*static, mover(0)], cam, g), lo, hi, res, truncation=0.1
        )
        t_up, frac, full = [], [], 0
        for k in range(1, NOISY_STEPS + 1):
            up = inc.update(synthetic_scan([*static, mover(k)], cam, g))
            t_up.append(up.seconds)
            frac.append(up.changed_voxels / inc.occupancy.size)
            full += up.full_rebuild
        noisy.append(
            {
                "resolution": res,
                "truncation_m": 0.1,
                "updates": NOISY_STEPS,
                "full_rebuilds": full,
                "changed_voxel_fraction_median": statistics.median(frac),
                "update_ms_median": 1e3 * statistics.median(t_up),
            }
        )
        print(noisy[-1])

    out = {
        "scene": {
            "grid_lower": lo,
            "grid_upper": hi,
            "moving_sphere_radius_m": RADIUS,
            "step_m": 0.02,
            "safety_radius_m": SAFETY_RADIUS,
        },
        "scans": scans,
        "rows": rows,
        "fresh_noisy_scans": noisy,
        "machine": machine_info(),
        "source": source_fingerprint(),
    }
    (HERE / "sdf_update.json").write_text(json.dumps(out, indent=1) + "\n")
    md = [
        "# Incremental point-cloud SDF updates",
        "",
        "Written by `benchmarks/sdf_update.py` (single-threaded torch; shared 2-core CPU, "
        "timings vary by some tens of percent). Table-top scene (five boxes, ball, table) and "
        "a sphere of r = 5 cm moving 2 cm per step, 30 updates; clouds from the synthetic "
        f"{scans['camera']} depth camera with a frozen noisy background "
        f"({scans['points']} points).",
        "",
        f"Scans: background (once) {scans['background_scan_ms']:.0f} ms; per step "
        f"(moving sphere only) {scans['step_scan_ms_median']:.1f} ms median, "
        f"{scans['step_scan_ms_max']:.1f} ms max; a whole `synthetic_scan` of the scene "
        f"{scans['synthetic_scan_ms_median']:.0f} ms.",
        "",
        "| res | trunc. [m] | dtype | margin [vox] | covers eq. 3.2 (point / KUKA arm) "
        "| point_cloud_sdf [ms] | full truncated rebuild [ms] | incremental median / max [ms] "
        "| region (median / max of grid) | changed voxels (median) | full rebuilds "
        "| max abs diff to clamped rebuild [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cover = (
            f"{'yes' if r['covers_task_space_reward'] else 'no'} / "
            f"{'yes' if r['covers_kuka_arm_reward'] else 'no'}"
        )
        md.append(
            f"| {r['resolution']}^3 | {r['truncation_m']} | {r['dtype']} "
            f"| {r['margin_voxels_xyz']} | {cover} "
            f"| {r['point_cloud_sdf_ms']:.0f} | {r['full_truncated_rebuild_ms']:.0f} "
            f"| {r['incremental_ms_median']:.1f} / {r['incremental_ms_max']:.1f} "
            f"| {100 * r['region_fraction_median']:.1f}% / {100 * r['region_fraction_max']:.1f}% "
            f"| {r['changed_voxels_median']:.0f} | {r['full_rebuilds']}/{r['updates']} "
            f"| {r['max_abs_diff_to_clamped_rebuild']:.1e} |"
        )
    deepest = {
        res: min(r["most_negative_untruncated_m"] for r in rows if r["resolution"] == res)
        for res in RESOLUTIONS
    }
    inside = [t for t in TRUNCATIONS if any(d < -t for d in deepest.values())]
    md += [
        "",
        "Deepest (most negative) untruncated value over all steps: "
        + ", ".join(f"{d:.3f} m at {res}^3" for res, d in deepest.items())
        + ". "
        + (
            f"So with truncation {', '.join(map(str, inside))} m the clamp also acts inside "
            "obstacles, at vertices deeper than the truncation (here: inside the table slab "
            "and the filled columns under the boxes, where no trajectory goes); above that "
            "it acts only in free space."
            if inside
            else "So the clamp acts only in free space."
        ),
        "",
        "Without a background model (a fresh noisy `synthetic_scan` of the whole scene per "
        "step, truncation 0.1 m), depth noise flips surface voxels all over the table:",
        "",
        "| res | changed voxels (median, of grid) | full rebuilds | update median [ms] |",
        "|---|---|---|---|",
    ]
    for r in noisy:
        md.append(
            f"| {r['resolution']}^3 | {100 * r['changed_voxel_fraction_median']:.2f}% "
            f"| {r['full_rebuilds']}/{r['updates']} | {r['update_ms_median']:.0f} |"
        )
    md += ["", "```", json.dumps({**machine_info(), **source_fingerprint()}, indent=1), "```", ""]
    (HERE / "sdf_update.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
