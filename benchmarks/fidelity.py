"""Demo fidelity (issue 14): does the optimised distribution clear the obstacle AND still
look like the demonstrations?

Four parts, each with the library's default configuration unless named:

1. **Ten standard letter scenes** (`evaluate_letters.letter_scene`: LASA shape at T = 41, a
   circle r = 3 mm on the demo mean at t = 15, safety 1 mm): collision-free (1000 fresh
   samples), KL(q || d), jerk ratio, and the variance kept far from the obstacle, both as
   the issue defines it (var_far4: steps whose demo mean is more than 4 radii from the
   obstacle's surface) and as ``variance_ratio_distant`` (more than 25 % of the demos'
   extent), for
   - ``deformation``: the default (``optimizer.policy=deformation``, B = 0.05);
   - ``gaussian``: the previous default (``optimizer.policy=gaussian``, B = 1, coupled
     windows with the averaging consensus);
   - ``cpmp``: the Constrained-ProMP baseline (baselines/cpmp.py), default config.
   Bars: free >= 0.99, jerk ratio <= 1.5, both variance ratios in [0.8, 1.25], KL <= 200.
2. **Window sweep** on heee, sizes 3, 5, 11, 21, 41 (the default policy).
3. **A large detour**: five noisy demos of an arc (0.5 m long, spread a few mm) and a 3 cm
   circle on their mean path, safety 1 cm, in metres and in millimetres.
4. **Timing**: the letter runs' seconds (one thread).

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/fidelity.py`` from the repo root
(a few minutes). Writes benchmarks/fidelity.md and benchmarks/fidelity.json.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import torch
from evaluate_letters import (
    SHAPES,
    letter_scene,
    machine_info,
    markdown_table,
    source_fingerprint,
)

from torch_demoopt.baselines.cpmp import constrained_promp
from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.metrics import mean_squared_jerk
from torch_demoopt.optim.optimize import OptimizerConfig, WindowConfig, optimize
from torch_demoopt.scene import GridSDF, Sphere

HERE = Path(__file__).resolve().parent
N_SAMPLES = 1000
SEED = 0
RADIUS = 3.0  # the standard scene's obstacle [mm]
DISTANT = 0.25  # variance_ratio_distant: fraction of the demos' extent
BARS = "free >= 0.99, jerk <= 1.5, var_far4 and var_distant in [0.8, 1.25], KL <= 200"


def measure(q, d, sdf, positions, radius: float, seconds: float) -> dict:
    """The issue's measurements of one final distribution, from fresh samples."""
    g = torch.Generator().manual_seed(SEED + 1)
    with torch.no_grad():
        x, y = q.sample(N_SAMPLES, g), d.sample(N_SAMPLES, g)
        clearance = sdf(d.mean)  # (T,)
        flat = positions.reshape(-1, positions.shape[-1])
        extent = float((flat.amax(0) - flat.amin(0)).norm())
        ratio = (q.variance / d.variance).mean(-1)  # (T,)

        def over(mask):
            return float(ratio[mask].mean()) if bool(mask.any()) else None

        row = {
            "free": float((sdf(x) > 0).all(-1).double().mean()),
            "kl": float(q.kl(d)),
            "jerk": float(mean_squared_jerk(x) / mean_squared_jerk(y)),
            "var_far4": over(clearance > 4 * radius),
            "var_distant": over(clearance > DISTANT * extent),
            "var_all": float(ratio.mean()),
            "seconds": seconds,
        }
    row["bars"] = meets(row)
    return row


def meets(row: dict) -> bool:
    def kept(v):
        return v is None or 0.8 <= v <= 1.25

    return bool(
        row["free"] >= 0.99
        and row["jerk"] <= 1.5
        and kept(row["var_far4"])
        and kept(row["var_distant"])
        and row["kl"] <= 200
    )


def run_ours(d, reward, config: OptimizerConfig, window: WindowConfig):
    t0 = time.perf_counter()
    res = optimize(d, reward, config, window, generator=torch.Generator().manual_seed(SEED))
    return res.final, time.perf_counter() - t0, res


METHODS = {
    "deformation": (OptimizerConfig(), WindowConfig()),
    "gaussian": (OptimizerConfig(policy="gaussian", B=1.0), WindowConfig()),
}


def letters(shapes=SHAPES) -> list[dict]:
    rows = []
    for shape in shapes:
        sc = letter_scene(shape)
        d, sdf, positions = sc["demos"], sc["sdf"], sc["positions"]
        for name, (config, window) in METHODS.items():
            q, secs, res = run_ours(d, sc["reward"], config, window)
            row = measure(q, d, sdf, positions, RADIUS, secs)
            rows.append({"shape": shape, "method": name, **row, "iterations": res.iterations})
            print(shape, name, {k: row[k] for k in ("free", "kl", "jerk", "var_far4")}, flush=True)
        t0 = time.perf_counter()
        cp = constrained_promp(positions, sdf, safety_radius=sc["reward"].safety_radius)
        row = measure(cp.distribution, d, sdf, positions, RADIUS, time.perf_counter() - t0)
        rows.append({"shape": shape, "method": "cpmp", **row, "iterations": cp.iterations})
        print(shape, "cpmp", {k: row[k] for k in ("free", "kl", "jerk", "var_far4")}, flush=True)
    return rows


def window_sweep(sizes=(3, 5, 11, 21, 41)) -> list[dict]:
    sc = letter_scene("heee")
    rows = []
    for size in sizes:
        q, secs, res = run_ours(
            sc["demos"], sc["reward"], OptimizerConfig(), WindowConfig(str(size))
        )
        row = measure(q, sc["demos"], sc["sdf"], sc["positions"], RADIUS, secs)
        rows.append({"window": size, **row, "iterations": res.iterations})
        print("window", size, row, flush=True)
    return rows


def arc_demos(unit: float) -> torch.Tensor:
    """(5, 41, 2) noisy demos of a 0.5 m arc, spread a few mm, in metres x unit."""
    g = torch.Generator().manual_seed(0)
    T, K = 41, 5  # noqa: N806
    s = torch.linspace(0, 1, T, dtype=torch.float64)
    base = torch.stack([0.5 * s, 0.1 * torch.sin(torch.pi * s)], -1)
    bump = torch.sin(torch.pi * s)[None, :, None]
    offsets = 0.003 * torch.randn(K, 1, 2, generator=g, dtype=torch.float64) * bump
    noise = 0.001 * torch.randn(K, T, 2, generator=g, dtype=torch.float64)
    return (base + offsets + noise) * unit


def detour() -> list[dict]:
    rows = []
    for unit, name in ((1.0, "m"), (1000.0, "mm")):
        positions = arc_demos(unit)
        d = fit_trajectory_gaussian(positions)
        centre, radius, safety = d.mean[20], 0.03 * unit, 0.01 * unit
        flat = positions.reshape(-1, 2)
        sdf = GridSDF.from_primitives(
            [Sphere(tuple(centre.tolist()), radius)],
            flat.amin(0) - 0.1 * unit,
            flat.amax(0) + 0.1 * unit,
            256,
            dtype=torch.float64,
        )
        reward = ObstacleReward(sdf, safety, 100.0)
        for method, (config, window) in METHODS.items():
            q, secs, res = run_ours(d, reward, config, window)
            row = measure(q, d, sdf, positions, radius, secs)
            spread = float(d.variance[20].sqrt().max())
            deviation = float((q.mean - d.mean).norm(dim=-1).max())
            rows.append(
                {
                    "units": name,
                    "method": method,
                    **row,
                    "deviation_in_demo_std": deviation / spread,
                    "status": res.status,
                }
            )
            print("detour", name, method, rows[-1], flush=True)
    return rows


def summary(rows: list[dict]) -> list[dict]:
    out = []
    for method in ("deformation", "gaussian", "cpmp"):
        rs = [r for r in rows if r["method"] == method]

        def med(key, rs=rs):
            vals = [r[key] for r in rs if r[key] is not None]
            return statistics.median(vals) if vals else None

        out.append(
            {
                "method": method,
                "scenes meeting all bars": f"{sum(r['bars'] for r in rs)}/{len(rs)}",
                "free min": min(r["free"] for r in rs),
                "KL median": med("kl"),
                "KL max": max(r["kl"] for r in rs),
                "jerk median": med("jerk"),
                "jerk max": max(r["jerk"] for r in rs),
                "var_far4 median": med("var_far4"),
                "var_distant median": med("var_distant"),
                "seconds median": med("seconds"),
            }
        )
    return out


def main() -> None:
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows = letters()
    sweep = window_sweep()
    arcs = detour()
    info = {"machine": machine_info(), "source": source_fingerprint()}
    cols = [
        ("shape", "shape"),
        ("method", "method"),
        ("free", "collision-free"),
        ("kl", "KL(q‖d)"),
        ("jerk", "jerk ratio"),
        ("var_far4", "var far (4 r)"),
        ("var_distant", "var distant"),
        ("var_all", "var all steps"),
        ("seconds", "s"),
        ("bars", "all bars"),
    ]
    summary_cols = [(k, k) for k in summary(rows)[0]]
    sweep_cols = [("window", "window"), *cols[2:]]
    arc_cols = [
        ("units", "units"),
        ("method", "policy"),
        *cols[2:5],
        ("deviation_in_demo_std", "max mean deviation [demo std]"),
        ("status", "status"),
        ("seconds", "s"),
    ]
    text = "\n\n".join(
        [
            "# Demo fidelity (issue 14): `benchmarks/fidelity.py`",
            f"Bars per scene: {BARS}. 1000 fresh samples per distribution, seed 0, one "
            "thread. deformation = the default (optimizer.policy=deformation, B = 0.05); "
            "gaussian = the previous default (policy=gaussian, B = 1); cpmp = "
            "baselines/cpmp.py. var far (4 r): steps whose demo mean is more than 4 obstacle "
            "radii from its surface; var distant: more than 25 % of the demos' extent.",
            "## Ten standard letter scenes: summary",
            markdown_table(summary(rows), summary_cols),
            "## Ten standard letter scenes",
            markdown_table(rows, cols),
            "## Window sweep on heee (default policy)",
            markdown_table(sweep, sweep_cols),
            "## A large detour: 0.5 m arc, 3 cm circle on the path, in m and mm",
            markdown_table(arcs, arc_cols),
            f"Total {time.perf_counter() - t0:.0f} s. Machine: `{json.dumps(info['machine'])}`; "
            f"source: `{json.dumps(info['source'])}`.",
        ]
    )
    (HERE / "fidelity.md").write_text(text + "\n")
    (HERE / "fidelity.json").write_text(
        json.dumps({"letters": rows, "window_sweep": sweep, "detour": arcs, **info}, indent=1)
    )
    print(text)


if __name__ == "__main__":
    main()
