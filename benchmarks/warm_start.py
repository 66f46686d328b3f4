"""Warm start against cold start after a small obstacle move, and the online demo (issue 7).

Part 1, **warm vs cold**. Pick-and-place (default config: T = 15, window 3/15, 200 samples,
B = 1, safety radius 5 cm), static scene setting A plus one obstacle, analytic SDF. For each
case the
distribution is first optimised cold for the obstacle at its old place (100 iterations);
then the obstacle moves by a few centimetres and both

* **warm**: `warm_start` from the old result (its distribution and eta; only the windows
  whose expected reward changed), and
* **cold**: `optimize` from the demonstrations' uncorrelated start (seed 3.1.3),

run with an iteration cap k in ``CAPS`` (tol = 0, so exactly k iterations, except that a
warm start with nothing to re-optimise stops at 0). Quality = collision-free rate of 1000
samples of the returned distribution against the moved obstacle, and KL to the demos.
Reported: per cap the median over ``SEEDS`` seeds, and per method the smallest cap whose
median collision-free rate reaches 0.99 (``-`` when none does).

Part 2, **the online demo**: `experiments/online.py` in-process for two scenarios (the
default sphere sweeping under the lift, and the same sphere through the middle of the
lift, the straddling case), with per-update wall time and collision-free rate.

Run: ``.venv/bin/python benchmarks/warm_start.py`` from the repo root (~2 min). Writes
benchmarks/warm_start.md, benchmarks/warm_start.json and benchmarks/warm_start.png.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, markdown_table, source_fingerprint

from torch_demoopt.config import register_configs
from torch_demoopt.costs.obstacle import ObstacleReward, collision_free
from torch_demoopt.optim.optimize import OptimizerConfig, WindowConfig, optimize
from torch_demoopt.optim.warm_start import warm_start
from torch_demoopt.scene import Scene

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
CAPS = [0, 3, 5, 10, 20, 40, 100]
SEEDS = [0, 1, 2]
BAR = 0.99
SAFETY = 0.05  # [m], the pick-and-place scenes' safety radius (conf/scene/pick_place_a.yaml)
TABLE = {"kind": "box", "center": [0.0, 0.25, -0.02], "size": [0.9, 0.8, 0.04]}
CASES = [  # name, obstacle before, obstacle after
    (
        "sphere under the lift, 5 cm along x",
        {"kind": "sphere", "center": [-0.05, 0.24, 0.25], "radius": 0.05},
        {"kind": "sphere", "center": [0.0, 0.24, 0.25], "radius": 0.05},
    ),
    (
        "setting C's block, 5 cm along -x",
        {"kind": "box", "center": [0.24, 0.34, 0.25], "size": [0.16, 0.08, 0.5]},
        {"kind": "box", "center": [0.19, 0.34, 0.25], "size": [0.16, 0.08, 0.5]},
    ),
    (
        "setting B's wall, 5 cm higher",
        {"kind": "box", "center": [0.0, 0.24, 0.17], "size": [0.72, 0.08, 0.34]},
        {"kind": "box", "center": [0.0, 0.24, 0.195], "size": [0.72, 0.08, 0.39]},
    ),
]
SCENARIOS = [
    ("sphere under the lift (default)", []),
    (
        "sphere through the lift",
        [
            "online.path_start=[-0.45,0.24,0.30]",
            "online.path_end=[0.45,0.24,0.30]",
            "online.scenario='sphere through the lift'",
        ],
    ),
    (
        "sphere through the lift, safety radius 0.03 m",
        [
            "online.path_start=[-0.45,0.24,0.30]",
            "online.path_end=[0.45,0.24,0.30]",
            "scene.safety_radius=0.03",
            "online.scenario='sphere through the lift, safety radius 0.03 m'",
        ],
    ),
    (
        "sphere under the lift, depth camera + grid at 96^3",
        [
            "online.scene_source=point_cloud",
            "scene.grid_resolution=96",
            "online.scenario='sphere under the lift, depth camera'",
        ],
    ),
]


def compose(overrides: list[str], name: str = "config"):
    from torch_demoopt.pipeline import compose as compose_config

    return compose_config(*overrides, config_name=name)


def problem():
    from torch_demoopt.tasks import build_problem

    register_configs()
    return build_problem(compose(["scene=pick_place_a"]))


def scene_of(obstacle) -> Scene:
    return Scene.from_config([TABLE, obstacle], 3, SAFETY)


def quality(dist, scene: Scene, demos) -> tuple[float, float]:
    g = torch.Generator().manual_seed(1234)
    x = dist.sample(1000, g)
    return float(collision_free(x, scene.analytic_sdf).double().mean()), float(dist.kl(demos))


def warm_vs_cold(prob) -> list[dict]:
    window = WindowConfig(size="3/15")
    rows = []
    for name, before, after in CASES:
        old, new = scene_of(before), scene_of(after)
        r_old = ObstacleReward(old.analytic_sdf, SAFETY, 100.0)
        r_new = ObstacleReward(new.analytic_sdf, SAFETY, 100.0)
        per = {("warm", k): [] for k in CAPS} | {("cold", k): [] for k in CAPS if k > 0}
        reopt = []
        for seed in SEEDS:
            base = optimize(
                prob.demo_dist,
                r_old,
                OptimizerConfig(tol=0.0),
                window,
                generator=torch.Generator().manual_seed(seed),
            )
            for k in CAPS:
                t = time.perf_counter()
                if k == 0:
                    dist, its = base.final, 0
                else:
                    w = warm_start(
                        base.final,
                        prob.demo_dist,
                        r_new,
                        before=r_old,
                        eta=base.eta,
                        config=OptimizerConfig(iterations=k, tol=0.0),
                        window=window,
                        generator=torch.Generator().manual_seed(100 + seed),
                    )
                    dist, its = w.final, w.iterations
                    if k == CAPS[-1]:
                        reopt.append(int(w.reoptimized.sum()) if w.reoptimized is not None else -1)
                per[("warm", k)].append(
                    (*quality(dist, new, prob.demo_dist), its, time.perf_counter() - t)
                )
                if k > 0:
                    t = time.perf_counter()
                    c = optimize(
                        prob.demo_dist,
                        r_new,
                        OptimizerConfig(iterations=k, tol=0.0),
                        window,
                        generator=torch.Generator().manual_seed(100 + seed),
                    )
                    per[("cold", k)].append(
                        (
                            *quality(c.final, new, prob.demo_dist),
                            c.iterations,
                            time.perf_counter() - t,
                        )
                    )
        for (method, k), vals in per.items():
            rows.append(
                {
                    "case": name,
                    "method": method,
                    "cap": k,
                    "collision_free": statistics.median(v[0] for v in vals),
                    "kl_to_demos": statistics.median(v[1] for v in vals),
                    "iterations": statistics.median(v[2] for v in vals),
                    "seconds": statistics.median(v[3] for v in vals),
                    "reoptimized_windows": statistics.median(reopt) if method == "warm" else None,
                }
            )
    return rows


def first_cap(rows, case, method, bar=BAR):
    ok = [
        r["cap"]
        for r in rows
        if r["case"] == case and r["method"] == method and r["collision_free"] >= bar
    ]
    return min(ok) if ok else None


def cold_final(rows, case) -> float:
    """Collision-free rate of the cold start at the largest cap: 'the same quality'."""
    return next(
        r["collision_free"]
        for r in rows
        if r["case"] == case and r["method"] == "cold" and r["cap"] == CAPS[-1]
    )


def online_demos(tmp: Path) -> list[dict]:
    from torch_demoopt.pipeline import run_online

    out = []
    for name, overrides in SCENARIOS:
        cfg = compose(
            [
                *overrides,
                "logger.progress=false",
                "logger.figures=false",
                "logger.tensorboard=false",
            ],
            "online",
        )
        run_dir = tmp / name.replace(" ", "_")
        run_dir.mkdir(parents=True, exist_ok=True)
        m = run_online(cfg, run_dir).metrics
        rows = json.loads((run_dir / "online.json").read_text())
        out.append({"scenario": name, "metrics": m, "rows": rows})
    return out


def plot(demos: list[dict], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    for d in demos:
        t = [r["time"] for r in d["rows"]]
        axes[0].plot(t, [1e3 * r["seconds"] for r in d["rows"]], "o-", ms=3, label=d["scenario"])
        axes[1].plot(
            t, [r["collision_free_rate"] for r in d["rows"]], "o-", ms=3, label=d["scenario"]
        )
    axes[0].axhline(100, color="tab:red", ls="--", label="budget")
    axes[0].set_ylabel("update wall time [ms]")
    axes[1].axhline(BAR, color="tab:red", ls="--")
    axes[1].set_ylabel("collision-free rate")
    axes[1].set_xlabel("simulated time [s]")
    axes[0].legend()
    axes[1].legend()
    fig.savefig(path, dpi=100)


def main() -> None:
    import tempfile

    torch.set_num_threads(1)
    start = time.perf_counter()
    prob = problem()
    rows = warm_vs_cold(prob)
    with tempfile.TemporaryDirectory() as tmp:
        demos = online_demos(Path(tmp))
    summary = [
        {
            "case": name,
            "warm": first_cap(rows, name, "warm"),
            "cold": first_cap(rows, name, "cold"),
            "cold_100": cold_final(rows, name),
            "warm_same": first_cap(rows, name, "warm", cold_final(rows, name) - 0.005),
            "cold_same": first_cap(rows, name, "cold", cold_final(rows, name) - 0.005),
            "reoptimized": next(
                r["reoptimized_windows"]
                for r in rows
                if r["case"] == name and r["method"] == "warm"
            ),
        }
        for name, _, _ in CASES
    ]
    online_rows = [
        {
            "scenario": d["scenario"],
            "updates": d["metrics"]["updates"],
            "max_ms": 1e3 * d["metrics"]["seconds_max"],
            "median_ms": 1e3 * d["metrics"]["seconds_median"],
            "within": d["metrics"]["within_budget_fraction"],
            "cf_fraction": d["metrics"]["collision_free_fraction"],
            "cf_min": d["metrics"]["collision_free_rate_min"],
            "below": ", ".join(
                f"t={s['time']:.1f} s ({s['collision_free_rate']:.3f})"
                for s in d["metrics"]["below_bar_steps"]
            )
            or "none",
            "iters": d["metrics"]["iterations_mean"],
            "sdf_ms": 1e3 * d["metrics"]["sdf_seconds_max"],
            "reopt": d["metrics"]["reoptimized_windows_mean"],
        }
        for d in demos
    ]
    plot(demos, HERE / "warm_start.png")
    md = [
        "# Warm start vs cold start, and the online demo (benchmarks/warm_start.py)",
        "",
        "Pick-and-place, default config (T = 15, window 3/15, 200 samples, B = 1, safety "
        "radius 5 cm), static scene "
        "setting A plus the obstacle, analytic SDF. Cold: from the demonstrations' uncorrelated "
        "start. Warm: `warm_start` from a 100-iteration cold result for the obstacle's old place. "
        f"Exactly k iterations (tol = 0); medians over {len(SEEDS)} seeds; collision-free rate of "
        "1000 samples against the moved obstacle.",
        "",
        "## Iterations needed",
        "",
        "Smallest cap k (of " + ", ".join(map(str, CAPS)) + ") whose median collision-free rate "
        "reaches 0.99, and reaches the same quality as the cold start after 100 iterations "
        "(its rate - 0.005); `-`: no cap does.",
        "",
        markdown_table(
            summary,
            [
                ("case", "move"),
                ("warm", "warm: c.-f. >= 0.99"),
                ("cold", "cold: c.-f. >= 0.99"),
                ("cold_100", "cold, 100 its: c.-f."),
                ("warm_same", "warm: same quality"),
                ("cold_same", "cold: same quality"),
                ("reoptimized", "windows re-optimised (of 13)"),
            ],
        ),
        "",
        "## Per iteration cap",
        "",
        markdown_table(
            rows,
            [
                ("case", "move"),
                ("method", "start"),
                ("cap", "k"),
                ("collision_free", "collision-free"),
                ("kl_to_demos", "KL to demos"),
                ("seconds", "time [s]"),
            ],
        ),
        "",
        "## The online demo (experiments/online.py, 10 Hz, budget 100 ms per update)",
        "",
        markdown_table(
            online_rows,
            [
                ("scenario", "scenario"),
                ("updates", "updates"),
                ("max_ms", "max [ms]"),
                ("median_ms", "median [ms]"),
                ("within", "within budget"),
                ("cf_fraction", "updates c.-f. >= 0.99"),
                ("cf_min", "min c.-f."),
                ("below", "updates below 0.99"),
                ("iters", "iterations / update"),
                ("sdf_ms", "field update max [ms]"),
                ("reopt", "windows re-optimised / update"),
            ],
        ),
        "",
        f"Total runtime {time.perf_counter() - start:.0f} s on this CPU (1 torch thread); "
        f"load average at the end {machine_info().get('loadavg_1_5_15')}.",
        "",
    ]
    (HERE / "warm_start.md").write_text("\n".join(md))
    payload = {
        "machine": machine_info(),
        "source": source_fingerprint(),
        "warm_vs_cold": rows,
        "summary": summary,
        "online": [
            {"scenario": d["scenario"], "metrics": d["metrics"], "rows": d["rows"]} for d in demos
        ],
    }
    (HERE / "warm_start.json").write_text(json.dumps(payload, indent=1))
    print("\n".join(md))


if __name__ == "__main__":
    main()
