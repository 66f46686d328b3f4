"""Timing of the online and scene parts of the pick-and-place pipeline (issue 3 targets).

- **Conditioning**: one query, `condition_on_goal` of the ProMP of the optimised setting-D
  distribution (default config: J = 15 basis functions x 3 DoFs, end point of box 4,
  observation std 1 mm). Target <= 1 ms. Reported: median and 90th percentile of 1000
  queries after 50 warm-up queries, plus the ProMP projection of the distribution
  (`promp_from_distribution`, done once per optimisation).
- **SDF from a point cloud**: 200 000 points of a synthetic depth-camera scan of setting D
  (rendered at 1024 x 768 and subsampled to exactly 200 000 points) -> occupancy ->
  column fill -> distance transforms on a 128^3 grid over the table (`point_cloud_sdf`).
  Target <= 2 s. Reported: median of 3 builds, and the same including reading the cloud
  from a binary PLY file.

Single-threaded torch (as the experiments run). Run:
``.venv/bin/python benchmarks/pick_place_timing.py`` from the repo root. Writes
benchmarks/pick_place_timing.json and benchmarks/pick_place_timing.md.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, source_fingerprint
from pick_place_table import compose

from torch_demoopt.optim.optimize import optimize
from torch_demoopt.promp.pipeline import condition_on_goal, promp_from_distribution
from torch_demoopt.scene.depth_camera import PinholeCamera, synthetic_scan
from torch_demoopt.scene.point_cloud import (
    clear_cache,
    point_cloud_sdf,
    point_cloud_sdf_from_file,
    save_point_cloud,
)
from torch_demoopt.scene.primitives import primitive_from_dict
from torch_demoopt.tasks import build_problem

HERE = Path(__file__).resolve().parent
TARGETS = {"condition_ms": 1.0, "sdf_build_s": 2.0}
N_POINTS = 200_000


def time_conditioning() -> dict:
    conf = compose(["scene=pick_place_d"])
    problem = build_problem(conf)
    result = optimize(
        problem.demo_dist,
        problem.reward_fn,
        conf.optimizer,
        conf.window,
        conf.merge,
        generator=torch.Generator().manual_seed(conf.seed),
    )
    t0 = time.perf_counter()
    promp = promp_from_distribution(result.final, conf.promp)
    projection = time.perf_counter() - t0
    goal = problem.goals[3]
    for _ in range(50):
        condition_on_goal(promp, goal, conf.promp.observation_std, conf.promp.phase)
    times = []
    for _ in range(1000):
        t0 = time.perf_counter()
        condition_on_goal(promp, goal, conf.promp.observation_std, conf.promp.phase)
        times.append(time.perf_counter() - t0)
    times.sort()
    return {
        "n_weights": promp.n_weights,
        "condition_ms_median": 1e3 * statistics.median(times),
        "condition_ms_p90": 1e3 * times[int(0.9 * len(times))],
        "projection_ms": 1e3 * projection,
    }


def time_sdf() -> dict:
    conf = compose(["scene=pick_place_d"])
    sc = conf.scene
    prims = [primitive_from_dict(d, 3, index=i) for i, d in enumerate(sc.obstacles)]
    cam = PinholeCamera(width=1024, height=768)
    pts = synthetic_scan(prims, cam, torch.Generator().manual_seed(0))
    if len(pts) < N_POINTS:
        raise RuntimeError(f"the scan has only {len(pts)} points; render a larger image")
    pts = pts[torch.randperm(len(pts), generator=torch.Generator().manual_seed(1))[:N_POINTS]]
    builds = []
    for _ in range(3):
        t0 = time.perf_counter()
        sdf = point_cloud_sdf(pts, sc.grid_lower, sc.grid_upper, 128, fill=sc.fill)
        builds.append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory() as tmp:
        path = save_point_cloud(Path(tmp) / "scan.ply", pts)
        with_io = []
        for _ in range(3):
            clear_cache()
            t0 = time.perf_counter()
            point_cloud_sdf_from_file(path, sc.grid_lower, sc.grid_upper, 128, fill=sc.fill)
            with_io.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        point_cloud_sdf_from_file(path, sc.grid_lower, sc.grid_upper, 128, fill=sc.fill)
        cached = time.perf_counter() - t0
    return {
        "points": int(len(pts)),
        "resolution": list(sdf.resolution),
        "grid_mb": sdf.values.numel() * sdf.values.element_size() / 2**20,
        "sdf_build_s_median": statistics.median(builds),
        "sdf_build_with_ply_s_median": statistics.median(with_io),
        "sdf_cached_lookup_s": cached,
    }


def main() -> None:
    torch.set_num_threads(1)
    cond = time_conditioning()
    sdf = time_sdf()
    res = {
        "conditioning": cond,
        "sdf": sdf,
        "targets": TARGETS,
        "machine": machine_info(),
        "source": source_fingerprint(),
    }
    (HERE / "pick_place_timing.json").write_text(json.dumps(res, indent=1) + "\n")
    ok_c = cond["condition_ms_median"] <= TARGETS["condition_ms"]
    ok_s = sdf["sdf_build_s_median"] <= TARGETS["sdf_build_s"]
    md = [
        "# Pick-and-place timing",
        "",
        "Written by `benchmarks/pick_place_timing.py` (single-threaded torch).",
        "",
        "| what | measured | target | met |",
        "|---|---|---|---|",
        f"| one conditioning query (ProMP with {cond['n_weights']} weights, end point of box 4), "
        f"median of 1000 | {cond['condition_ms_median']:.3f} ms "
        f"(p90 {cond['condition_ms_p90']:.3f} ms) "
        f"| <= {TARGETS['condition_ms']} ms | {'yes' if ok_c else 'no'} |",
        f"| ProMP projection of the optimised distribution (once per optimisation) | "
        f"{cond['projection_ms']:.2f} ms | - | - |",
        f"| SDF from a {sdf['points']}-point cloud at {sdf['resolution'][0]}^3, median of 3 | "
        f"{sdf['sdf_build_s_median']:.2f} s | <= {TARGETS['sdf_build_s']} s | "
        f"{'yes' if ok_s else 'no'} |",
        f"| the same, reading the cloud from a binary PLY | "
        f"{sdf['sdf_build_with_ply_s_median']:.2f} s | - | - |",
        f"| the same scene again (cached within the process) | "
        f"{sdf['sdf_cached_lookup_s'] * 1e3:.2f} ms | - | - |",
        f"| grid memory (float64 values) | {sdf['grid_mb']:.1f} MB | modest | - |",
        "",
        "```",
        json.dumps({**machine_info(), **source_fingerprint()}, indent=1),
        "```",
        "",
    ]
    (HERE / "pick_place_timing.md").write_text("\n".join(md))
    print("\n".join(md[4:11]))


if __name__ == "__main__":
    main()
