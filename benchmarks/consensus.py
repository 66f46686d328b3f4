"""The two consensus steps of the coupled loop: ``window.consensus`` "average" vs "global".

"average" (the task-space default; ``auto`` picks "global" in joint space) re-assembles the
window updates by the averaging of seed eq. 3.25 plus a nearest-positive-definite repair;
"global" takes one update of the global Gaussian in information form
(torch_demoopt/optim/consensus.py, ``window.amax`` = 0.01).
Both run with everything else unchanged, seed 0, on:

* **pick-and-place A-D**: the default job of each setting (conf/scene/pick_place_{a..d},
  the config's optimizer, window 3/15, chain merge), as benchmarks/pick_place_table.py;
  again for B-D with ``scene.safety_radius=0.03``, the value the configs had when the
  consensus study was made (its prototype's numbers for global, KL 152 / 50 / 82, are
  reproduced there; the configs have used 0.05 since).
* **sphere**: setting A's demonstrations and table plus a sphere of radius 0.05 m at
  (-0.05, 0.24, 0.30) [m], analytic distance field, safety radius 0.03 m, weight 100 (the
  scene the consensus study used: a small obstacle most demos pass close to).
* **letters**: the 10 LASA shapes of the standard letter scene (benchmarks/
  evaluate_letters.py: T = 41, circle r = 3 mm on the demo mean at t = 15, safety 1 mm),
  the dataclass defaults (window 11).

Columns: ``collision_free`` (1000 samples, every point SDF > 0), ``kl_to_demos``
KL(final || d), ``far_kl``: the largest KL(final_w || d_w) over the *far windows* -- windows
none of whose steps is within S steps of a step where more than 1% of 1000 samples of d
are penalised by the reward (a fixed set per problem, the same for both consensus kinds;
"—" when there is none), ``n_far`` their number, ``jerk_ratio`` and ``variance_ratio_far``
as in torch_demoopt/metrics.py, ``seconds`` of `optimize()` (one torch thread on a shared
machine: approximate), ``iterations``, ``status``.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/consensus.py`` from the repo root
(about 2 minutes). Writes benchmarks/consensus.md and benchmarks/consensus.json.
"""

from __future__ import annotations

import dataclasses
import json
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
from pick_place_table import compose

from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.metrics import compute_metrics
from torch_demoopt.optim.optimize import (
    CONSENSUS,
    MergeConfig,
    OptimizerConfig,
    WindowConfig,
    optimize,
)
from torch_demoopt.optim.windows import Windows
from torch_demoopt.scene import Scene
from torch_demoopt.tasks import build_problem

HERE = Path(__file__).resolve().parent
SEED = 0
SETTINGS = ("a", "b", "c", "d")
SPHERE = {"kind": "sphere", "center": [-0.05, 0.24, 0.30], "radius": 0.05}
SPHERE_SAFETY = 0.03  # [m]
FAR_SAMPLES = 1000
FAR_RATE = 0.01  # a step is "near" when more than this fraction of d's samples is penalised
BAR = 0.99  # the collision-free bar of issues 2-3
STUDY_SAFETY = 0.03  # [m] the pick-and-place safety radius of the consensus study
GROUPS = ("pick-and-place", "pick-and-place, safety radius 0.03 m", "letters")

COLUMNS = [
    ("problem", "problem"),
    ("consensus", "consensus"),
    ("collision_free", "collision-free"),
    ("kl_to_demos", "KL to demos"),
    ("far_kl", "far-window KL (max)"),
    ("n_far", "far windows"),
    ("jerk_ratio", "jerk ratio"),
    ("variance_ratio_far", "var ratio far"),
    ("seconds", "time [s]"),
    ("iterations", "iterations"),
    ("status", "status"),
]


def pick_place_problems() -> list[dict]:
    """Settings A-D as configured, the sphere over setting A's table, B-D at 3 cm."""
    out = []
    for setting in SETTINGS:
        conf = compose([f"scene=pick_place_{setting}"])
        problem = build_problem(conf)
        out.append(
            {
                "group": GROUPS[0],
                "problem": setting.upper(),
                "demos": problem.demo_dist,
                "reward": problem.reward_fn,
                "sdf": problem.sdf,
                "safety": conf.scene.safety_radius,
                "optimizer": conf.optimizer,
                "window": conf.window,
                "merge": conf.merge,
            }
        )
        if setting == "a":
            table = list(conf.scene.obstacles)
            demos_a, optimizer, window, merge = (
                problem.demo_dist,
                conf.optimizer,
                conf.window,
                conf.merge,
            )
    scene = Scene.from_config([*table, SPHERE], 3, SPHERE_SAFETY)
    out.append(
        {
            "group": GROUPS[0],
            "problem": "sphere (A)",
            "demos": demos_a,
            "reward": ObstacleReward(scene.analytic_sdf, SPHERE_SAFETY, 100.0),
            "sdf": scene.analytic_sdf,
            "safety": SPHERE_SAFETY,
            "optimizer": optimizer,
            "window": window,
            "merge": merge,
        }
    )
    for setting in SETTINGS[1:]:
        conf = compose([f"scene=pick_place_{setting}", f"scene.safety_radius={STUDY_SAFETY}"])
        problem = build_problem(conf)
        out.append(
            {
                "group": GROUPS[1],
                "problem": setting.upper(),
                "demos": problem.demo_dist,
                "reward": problem.reward_fn,
                "sdf": problem.sdf,
                "safety": STUDY_SAFETY,
                "optimizer": conf.optimizer,
                "window": conf.window,
                "merge": conf.merge,
            }
        )
    return out


def letter_problems() -> list[dict]:
    out = []
    for shape in SHAPES:
        sc = letter_scene(shape)
        out.append(
            {
                "group": GROUPS[2],
                "problem": shape,
                "demos": sc["demos"],
                "reward": sc["reward"],
                "sdf": sc["sdf"],
                "safety": 1.0,
                "optimizer": OptimizerConfig(),
                "window": WindowConfig(),
                "merge": MergeConfig(),
            }
        )
    return out


def far_windows(problem: dict, layout: Windows) -> torch.Tensor:
    """(W,) bool: no step of the window within S steps of a step d's samples hit (> 1%)."""
    demos = problem["demos"]
    y = demos.sample(FAR_SAMPLES, torch.Generator().manual_seed(1000))  # (n, T, D)
    hit = (problem["reward"](y) != 0).double().mean(0) > FAR_RATE  # (T,)
    t = torch.arange(demos.T)
    hit_steps = t[hit.cpu()]
    if hit_steps.numel() == 0:
        return torch.ones(layout.W, dtype=torch.bool)
    dist = (t[:, None] - hit_steps[None, :]).abs().amin(-1)  # (T,) steps to the nearest hit
    return (dist[layout.steps()] > layout.size).all(-1)


def run(problem: dict, consensus: str, far: torch.Tensor) -> dict:
    window = dataclasses.replace(problem["window"], consensus=consensus)
    result = optimize(
        problem["demos"],
        problem["reward"],
        problem["optimizer"],
        window,
        problem["merge"],
        generator=torch.Generator().manual_seed(SEED),
    )
    layout = Windows.build(problem["demos"].T, window.size, window.stride)
    metrics = compute_metrics(
        result.final,
        result.demos,
        problem["sdf"],
        problem["safety"],
        layout.size,
        result,
        torch.Generator().manual_seed(SEED + 1),
    )
    starts = layout.starts
    window_kl = result.final.windows(starts, layout.size).kl(
        result.demos.windows(starts, layout.size)
    )  # (W,)
    return {
        "group": problem["group"],
        "problem": problem["problem"],
        "consensus": consensus,
        "amax": window.amax if consensus == "global" else None,
        "collision_free": metrics["collision_free_rate"],
        "safety_free": metrics["safety_free_rate"],
        "kl_to_demos": metrics["kl_to_demos"],
        "kl_initial": metrics["kl_to_demos_initial"],
        "far_kl": float(window_kl[far].max()) if bool(far.any()) else None,
        "n_far": int(far.sum()),
        "window_kl": [round(float(v), 2) for v in window_kl],
        "jerk_ratio": metrics["jerk_ratio"],
        "variance_ratio_far": metrics["variance_ratio_far"],
        "seconds": result.seconds,
        "iterations": result.iterations,
        "status": result.status,
    }


def reading(rows: list[dict]) -> list[str]:
    """Short conclusions computed from the rows."""

    def pick(group: str, consensus: str) -> list[dict]:
        return [r for r in rows if r["group"] == group and r["consensus"] == consensus]

    def span(values: list[float], digits: int = 0) -> str:
        values = [v for v in values if v is not None]
        if not values:
            return "—"
        return f"{min(values):.{digits}f}-{max(values):.{digits}f}"

    out = []
    same = []  # no rollout ever penalised: both kinds take the same reward-free step
    for group in GROUPS:
        pairs = list(zip(pick(group, "average"), pick(group, "global"), strict=True))
        same += [a["problem"] for a, g in pairs if a["kl_to_demos"] == g["kl_to_demos"]]
        pairs = [(a, g) for a, g in pairs if a["kl_to_demos"] != g["kl_to_demos"]]
        if not pairs:
            continue
        avg, glo = [a for a, _ in pairs], [g for _, g in pairs]
        below = [r["problem"] for r in glo if r["collision_free"] < BAR]
        below_avg = [r["problem"] for r in avg if r["collision_free"] < BAR]
        ratio = [a["kl_to_demos"] / g["kl_to_demos"] for a, g in zip(avg, glo, strict=True)]
        out.append(
            f"- **{group}**: KL to the demos {span([r['kl_to_demos'] for r in avg])} (average) "
            f"against {span([r['kl_to_demos'] for r in glo])} (global), {span(ratio, 1)}x "
            f"lower; jerk ratio {span([r['jerk_ratio'] for r in avg], 1)} against "
            f"{span([r['jerk_ratio'] for r in glo], 1)}; far-window KL "
            f"{span([r['far_kl'] for r in avg], 1)} against "
            f"{span([r['far_kl'] for r in glo], 1)}. Collision-free below {BAR}: "
            f"{', '.join(below_avg) or 'none'} (average), {', '.join(below) or 'none'} "
            f"(global; min {min(r['collision_free'] for r in glo):.3f})."
        )
    glo = [r for r in rows if r["consensus"] == "global"]
    avg = [r for r in rows if r["consensus"] == "average"]
    below = [f"{r['problem']} {r['collision_free']:.3f}" for r in glo if r["collision_free"] < BAR]
    out.append(
        "- The averaging consensus buys its collision-free rates with the demonstrations' "
        "correlations: its KL to the demos and its jerk ratio are large also where no "
        "obstacle is near (far-window KL up to "
        f"{max(r['far_kl'] or 0.0 for r in avg):.0f}). The global step keeps them "
        f"(far-window KL at most {max(r['far_kl'] or 0.0 for r in glo):.0f}) but misses "
        f"collision-free {BAR} on {len(below)} of {len(glo)} problems "
        f"({', '.join(below) or 'none'}). Hence `average` stays the task-space default "
        "(`window.consensus=auto` picks it there, and `global` in joint space) and `global` "
        "is an option (`window.consensus=global`, `window.amax`)."
    )
    if same:
        out.append(
            f"- {', '.join(same)}: no rollout is ever penalised, so both kinds run the loop's "
            "reward-free exact step only and return the same distribution (left out above)."
        )
    return out


def main() -> None:
    torch.set_num_threads(1)
    problems = pick_place_problems() + letter_problems()
    warm_up = {**problems[1], "optimizer": OptimizerConfig(iterations=3)}
    no_far = torch.zeros(Windows.build(warm_up["demos"].T, "3/15").W, dtype=torch.bool)
    for consensus in CONSENSUS:  # first-call costs out of the timings
        run(warm_up, consensus, no_far)
    rows = []
    for problem in problems:
        demos = problem["demos"]
        layout = Windows.build(demos.T, problem["window"].size, problem["window"].stride)
        far = far_windows(problem, layout)
        for consensus in CONSENSUS:
            row = run(problem, consensus, far)
            rows.append(row)
            print(
                f"{row['group']:14s} {row['problem']:11s} {consensus:8s} "
                f"cf {row['collision_free']:.3f} kl {row['kl_to_demos']:8.1f} "
                f"far {row['far_kl'] if row['far_kl'] is None else round(row['far_kl'], 1)} "
                f"(n {row['n_far']}) jerk {row['jerk_ratio']:.2f} {row['seconds']:.1f} s "
                f"{row['iterations']} it {row['status']}",
                flush=True,
            )
    text = [
        "# Consensus step of the coupled loop: average (task-space default) vs global",
        "",
        "Generated by `benchmarks/consensus.py` (module docstring: problems and column "
        f"definitions). Seed {SEED}; `window.amax` = {WindowConfig().amax} for global; "
        "times are from one torch thread on a shared machine and approximate.",
        "",
    ]
    for group in GROUPS:
        text += [
            f"## {group}",
            "",
            markdown_table([r for r in rows if r["group"] == group], COLUMNS),
            "",
        ]
    text += ["## Reading", "", *reading(rows), ""]
    (HERE / "consensus.md").write_text("\n".join(text))
    payload = {
        "rows": rows,
        "seed": SEED,
        "amax": WindowConfig().amax,
        "far_rule": f"no step within S of a step > {FAR_RATE} of {FAR_SAMPLES} d-samples hit",
        "machine": machine_info(),
        "source": source_fingerprint(),
        "run_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    (HERE / "consensus.json").write_text(json.dumps(payload, indent=2))
    print("\n".join(text))


if __name__ == "__main__":
    main()
