"""Timing benchmark of the optimisation loop (issues 2 and 14: letter <= 0.3 s, 3-D <= 0.1 s).

Two fixed problems, each run with the optimiser's default configuration as a user runs it
(`OptimizerConfig()`: the deformation policy, stopping when its convergence test says so,
so the iterations are reported with the time):

- **letter**: LASA heee at T = 41, D = 2, the standard letter scene of
  `evaluate_letters.py` (circle r = 3 mm on the demo mean at t = 15, safety radius 1 mm,
  weight 100, 256^2 grid SDF), window 11, 200 samples.
- **3-D**: T = 15, D = 3, window 3, 200 samples; 9 synthetic pick-and-place-like demos
  (generated below: minimum-jerk arcs from one start to three goals, three noisy demos
  per goal) and one sphere on the demo mean at the top of the arcs, which the middle demos
  cross; 96^3 grid SDF (the library's 3-D default resolution).

Each problem: one warm-up run, then the median of 3 timed runs (seeds 0-2), reported per
run and per iteration, against the targets. One extra letter run is profiled with cProfile
(top 15 functions by cumulative time, and by own time) so the slow parts are visible.

**Dispatch floor.** Each problem's tensor operations per iteration are counted (a
`TorchFunctionMode` that counts every torch call except attribute reads such as `.shape`,
over a 21- minus a 1-iteration run with the convergence test off), and the cost of one
operation on tiny tensors is measured (the median over add, mul, sum, where, bmm and a
Cholesky factorisation of 3x3 inputs, in inference mode). Their product, times the run's
iterations, is what the run would cost in eager PyTorch if every operation's arithmetic
took no time at all: a lower bound for this sequence of operations, which tells whether a
target is reachable by faster arithmetic or only by fewer operations.

Run: ``.venv/bin/python benchmarks/run.py`` (from the repo root). Writes
benchmarks/results.json and benchmarks/timing.png; prints a table.
"""

from __future__ import annotations

import cProfile
import io
import json
import math
import os
import pstats
import statistics
import time
from pathlib import Path

import torch
from evaluate_letters import (  # noqa: E402  (sibling script, shared scene + helpers)
    HERE,
    letter_scene,
    machine_info,
    markdown_table,
    source_fingerprint,
)
from torch.overrides import TorchFunctionMode

from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.distributions.fit import Regularization, fit_trajectory_gaussian
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizerConfig,
    WindowConfig,
    optimize,
)
from torch_demoopt.scene import GridSDF, Sphere

REPEATS = 3
TARGETS = {"letter": 0.3, "3d": 0.1}  # seconds per run (issue 2)


# ------------------------------------------------------------------ 3-D problem
def pick_and_place_demos(
    T: int = 15,  # noqa: N803
    per_goal: int = 3,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """(3 * per_goal, T, 3) end-effector positions [m] of pick-and-place-like motions.

    Minimum-jerk progress from one start to one of three goals on a table (z = 0.05 m),
    lifted over a sine arc; each demo has its own lift height, sideways bow and goal jitter.
    """
    s = torch.linspace(0.0, 1.0, T, dtype=dtype)
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5  # (T,) minimum-jerk 0 -> 1
    arc = torch.sin(math.pi * s)  # (T,) 0 -> 1 -> 0
    start = torch.tensor([0.0, 0.0, 0.05], dtype=dtype)
    goals = torch.tensor([[0.5, -0.2, 0.05], [0.5, 0.0, 0.05], [0.5, 0.2, 0.05]], dtype=dtype)
    demos = []
    for goal in goals:
        for _ in range(per_goal):
            noise = torch.randn(4, generator=generator, dtype=dtype)
            g = goal + torch.cat([0.01 * noise[:2], noise.new_zeros(1)])  # goal jitter in x, y
            lift = 0.20 + 0.03 * noise[2]  # arc height [m]
            bow = 0.02 * noise[3]  # sideways bow [m]
            direction = g - start
            side = torch.stack([-direction[1], direction[0], direction.new_zeros(())])
            side = side / side.norm()
            x = (
                start
                + progress[:, None] * direction
                + arc[:, None] * (lift * torch.tensor([0.0, 0.0, 1.0], dtype=dtype) + bow * side)
            )
            demos.append(x)
    return torch.stack(demos)  # (K, T, 3)


def problem_3d(dtype: torch.dtype = torch.float64) -> dict:
    gen = torch.Generator().manual_seed(0)
    positions = pick_and_place_demos(15, 3, gen, dtype)
    demos = fit_trajectory_gaussian(positions, Regularization())
    center = demos.mean[7]  # top of the arcs; the demos to the middle goal pass through it
    obstacle = Sphere(tuple(center.tolist()), 0.05)
    flat = positions.reshape(-1, 3)
    sdf = GridSDF.from_primitives(
        [obstacle], flat.amin(0) - 0.1, flat.amax(0) + 0.1, 96, dtype=dtype
    )
    reward = ObstacleReward(sdf, 0.02, 100.0)
    # how many demos the sphere actually blocks
    crossing = int((sdf(positions) <= 0).any(-1).sum())
    return {
        "positions": positions,
        "demos": demos,
        "sdf": sdf,
        "reward": reward,
        "window": WindowConfig(size="3"),
        "center": center,
        "radius": 0.05,
        "safety_radius": 0.02,
        "demos_crossing": crossing,
    }


def problem_letter(dtype: torch.dtype = torch.float64) -> dict:
    sc = letter_scene("heee", 41, dtype)
    return {
        **sc,
        "window": WindowConfig(size="11"),
        "radius": 3.0,
        "safety_radius": 1.0,
        "demos_crossing": int((sc["sdf"](sc["positions"]) <= 0).any(-1).sum()),
    }


# ------------------------------------------------------------------------ timing
def one_run(problem: dict, seed: int):
    config = OptimizerConfig()
    gen = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    res = optimize(
        problem["demos"], problem["reward"], config, problem["window"], MergeConfig(), gen
    )
    wall = time.perf_counter() - t0
    return res, wall


def time_problem(name: str, problem: dict) -> dict:
    print(f"{name}: warm-up", flush=True)
    one_run(problem, 100)
    walls, inner, iters = [], [], []
    res = None
    for i in range(REPEATS):
        res, wall = one_run(problem, i)
        walls.append(wall)
        inner.append(res.seconds)
        iters.append(res.iterations)
        print(f"{name}: run {i + 1}/{REPEATS}: {wall:.3f} s, {res.iterations} it", flush=True)
    med = statistics.median(walls)
    with torch.no_grad():
        x = res.final.sample(1000, torch.Generator().manual_seed(1))
        cfree = float((problem["sdf"](x) > 0).all(-1).double().mean())
    d = problem["demos"]
    return {
        "problem": name,
        "T": d.T,
        "D": d.D,
        "K": int(problem["positions"].shape[0]),
        "window": int(problem["window"].size),
        "samples": OptimizerConfig().samples,
        "iterations": int(statistics.median(iters)),
        "seconds_per_run_median": med,
        "seconds_per_run_all": walls,
        "seconds_per_run_min": min(walls),
        "optimize_seconds_all": inner,
        "ms_per_iteration": 1e3 * med / statistics.median(iters),
        "target_seconds": TARGETS[name],
        "meets_target": med <= TARGETS[name],
        "speedup_needed": med / TARGETS[name],
        "collision_free_rate_last_run": cfree,
        "demos_crossing_obstacle": problem["demos_crossing"],
    }


class _CountOps(TorchFunctionMode):
    """Counts torch calls (functions, methods, operators), not attribute reads."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        if getattr(func, "__name__", "") != "__get__":  # .shape, .dtype, ...
            self.calls += 1
        return func(*args, **(kwargs or {}))


def ops_per_iteration(problem: dict) -> float:
    """Tensor operations of one iteration: a 21- minus a 1-iteration run, over 20."""
    counts = []
    for iterations in (1, 21):
        config = OptimizerConfig(iterations=iterations, tol=0.0)
        with _CountOps() as counter:
            optimize(
                problem["demos"],
                problem["reward"],
                config,
                problem["window"],
                MergeConfig(),
                torch.Generator().manual_seed(0),
            )
        counts.append(counter.calls)
    return (counts[1] - counts[0]) / 20


def dispatch_cost_us(repeats: int = 20000) -> float:
    """Median cost [us] of one eager operation on tiny tensors, in inference mode."""
    a = torch.ones(3, dtype=torch.float64)
    m = torch.eye(3, dtype=torch.float64).expand(2, 3, 3).contiguous()
    ops = [
        lambda: a + a,
        lambda: a * a,
        lambda: a.sum(-1),
        lambda: torch.where(a > 0, a, a),  # two operations
        lambda: m @ m,
        lambda: torch.linalg.cholesky_ex(m),
    ]
    per_op = [1.0, 1.0, 1.0, 2.0, 1.0, 1.0]
    costs = []
    with torch.inference_mode():
        for op, n in zip(ops, per_op, strict=True):
            for _ in range(repeats // 10):
                op()
            t0 = time.perf_counter()
            for _ in range(repeats):
                op()
            costs.append((time.perf_counter() - t0) / repeats / n * 1e6)
    return statistics.median(costs)


def profile_letter(problem: dict, top: int = 15) -> dict:
    prof = cProfile.Profile()
    prof.enable()
    one_run(problem, 0)
    prof.disable()
    out = {}
    for key in ("cumulative", "tottime"):
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).strip_dirs().sort_stats(key).print_stats(top)
        text = buf.getvalue()
        # drop pstats' preamble up to the column header
        out[key] = text[text.find("   ncalls") :].rstrip() if "   ncalls" in text else text
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    labels = [f"{r['problem']}\nT={r['T']} D={r['D']} S={r['window']}" for r in rows]
    xs = range(len(rows))
    ax.bar(
        xs,
        [r["seconds_per_run_median"] for r in rows],
        color="tab:blue",
        alpha=0.7,
        label=f"median of {REPEATS} runs",
    )
    for i, r in enumerate(rows):
        ax.plot([i] * len(r["seconds_per_run_all"]), r["seconds_per_run_all"], "k.", ms=6)
        lines = [("target_seconds", "tab:red", "--", "target")]
        lines.append(("dispatch_floor_seconds_per_run", "tab:gray", ":", "dispatch floor"))
        for key, color, style, label in lines:
            ax.hlines(
                r[key],
                i - 0.4,
                i + 0.4,
                colors=color,
                linestyles=style,
                label=label if i == 0 else None,
            )
        ax.annotate(
            f"{r['seconds_per_run_median']:.2f} s\n({r['ms_per_iteration']:.1f} ms/it)",
            (i + 0.2, r["seconds_per_run_median"]),
            ha="left",
            va="bottom",
            fontsize=9,
        )
    ax.set_xticks(list(xs), labels)
    ax.set_yscale("log")
    ax.set_ylabel("seconds per run (default configuration)")
    ax.set_title(f"optimize() on 1 thread, torch {torch.__version__}")
    ax.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    torch.set_num_threads(1)
    load_before = list(os.getloadavg())
    problems = {"letter": problem_letter(), "3d": problem_3d()}
    rows = [time_problem(name, p) for name, p in problems.items()]
    per_op = dispatch_cost_us()
    for row, p in zip(rows, problems.values(), strict=True):
        row["ops_per_iteration"] = ops_per_iteration(p)
        row["dispatch_us_per_op"] = per_op
        row["dispatch_floor_ms_per_iteration"] = row["ops_per_iteration"] * per_op * 1e-3
        row["dispatch_floor_seconds_per_run"] = (
            row["dispatch_floor_ms_per_iteration"] * row["iterations"] * 1e-3
        )
    print("profiling one letter run (cProfile)", flush=True)
    prof = profile_letter(problems["letter"])
    machine = machine_info()
    machine["loadavg_before"] = load_before
    results = {
        "machine": machine,
        "source": source_fingerprint(),
        "settings": {
            "repeats": REPEATS,
            "warmup": 1,
            "optimizer": "OptimizerConfig() defaults (converged by its own test)",
            "policy": OptimizerConfig().policy,
            "letter": "LASA heee, T=41, circle r=3 mm at demo mean t=15, safety 1 mm, "
            "weight 100, GridSDF 256^2 over demo bounds + 10 mm",
            "3d": "9 synthetic pick-and-place demos (3 goals x 3), T=15, sphere r=0.05 m at "
            "demo mean t=7, safety 0.02 m, weight 100, GridSDF 96^3 over demo bounds "
            "+ 0.1 m",
        },
        "timing": rows,
        "profile_letter_top15": prof,
    }
    (HERE / "results.json").write_text(json.dumps(results, indent=2))
    plot(rows, HERE / "timing.png")

    cols = [
        ("problem", "problem"),
        ("T", "T"),
        ("D", "D"),
        ("K", "K"),
        ("window", "window"),
        ("samples", "samples"),
        ("iterations", "it"),
        ("seconds_per_run_median", "s / run (median)"),
        ("ms_per_iteration", "ms / it"),
        ("target_seconds", "target s / run"),
        ("meets_target", "meets target"),
        ("speedup_needed", "x over target"),
        ("ops_per_iteration", "ops / it"),
        ("dispatch_floor_seconds_per_run", "dispatch floor s / run"),
        ("collision_free_rate_last_run", "collision-free"),
    ]
    print()
    print(markdown_table(rows, cols))
    print()
    print(
        f"machine: {machine['cpu']}, {machine['cpu_count']} cores, torch {machine['torch']}, "
        f"{machine['torch_threads']} thread; load average before {load_before}"
    )
    print(
        f"dispatch floor: ops per iteration x {per_op:.2f} us per operation on tiny tensors "
        "(the run's cost if no operation did any arithmetic)"
    )
    print()
    print("letter run, cProfile, top 15 by cumulative time:")
    print(prof["cumulative"])
    print()
    print("letter run, cProfile, top 15 by own time:")
    print(prof["tottime"])
    print("\nwrote benchmarks/results.json, benchmarks/timing.png")


if __name__ == "__main__":
    main()
