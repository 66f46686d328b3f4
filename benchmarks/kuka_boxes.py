"""The KUKA picks up the ball (issue 15): joint-space pick-and-place with all five boxes,
against the issue's bars, and what one such run costs.

- **Settings A-D x seeds 0 and 1**, default configuration, ``task=pick_place
  scene=pick_place_<s> robot=kuka_iiwa14 space=joint promp.condition_on=[1,2,3,4,5]``,
  through `torch_demoopt.run` (figures, TensorBoard and progress off; 1000 samples per
  metric): the optimised distribution's whole-arm collision-free rate, joint-limit rate
  and ``ee_start_error``; for every box the conditioned ProMP's end-effector error at the
  box (end) and at the grasp (start), whole-arm collision-free rate, joint jerk ratio,
  whether the clearance search found a collision-free posture at the box (``reachable``,
  with its best clearance) and whether the ProMP was refined.
- **Time of one run** with five boxes: the wall time of `run` in this process, split into
  the optimisation (``optimize_seconds``), the conditioning of the five boxes (the stage's
  ``condition_seconds`` x 5: clearance search, conditioning, refinement check and any
  refinement) and the rest (IK of the demos, metrics of the optimised distribution and of
  the five ProMPs). Python's and torch's imports are not in it (about 3.5 s for the CLI),
  nor torch.optim's first-use import of ``torch._dynamo`` (about 1.4 s, paid by the first
  run of a process: a warm-up run comes first).
- **Two cheaper designs** of the optimisation, seed 0: ``optimizer.samples=100
  optimizer.rollouts=500`` (half the rollouts per iteration), and that with
  ``optimizer.patience=5`` (the convergence block, and so the fewest iterations, halved).

Bars (issue 15): ``ee_start_error`` <= 1 cm, whole-arm collision-free >= 0.99, joint-limit
rate >= 0.999; boxes 2 and 4 (and 1, 3, 5 wherever reachable): within 1 cm of the box and
of the grasp, whole-arm collision-free >= 0.95; one run with five boxes <= 5 s.

Single-threaded torch. From the repository root: ``.venv/bin/python benchmarks/kuka_boxes.py``
(about 8 minutes). Writes benchmarks/kuka_boxes.md and benchmarks/kuka_boxes.json.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, source_fingerprint

from torch_demoopt.pipeline import compose, run

HERE = Path(__file__).resolve().parent
SETTINGS = "abcd"
SEEDS = (0, 1)
BOXES = (1, 2, 3, 4, 5)
QUIET = ("logger.figures=false", "logger.tensorboard=false", "logger.progress=false")
DESIGNS = {
    "default": (),
    "samples 100, rollouts 500": ("optimizer.samples=100", "optimizer.rollouts=500"),
    "samples 100, rollouts 500, patience 5": (
        "optimizer.samples=100",
        "optimizer.rollouts=500",
        "optimizer.patience=5",
    ),
}
BAR_CM = 0.01  # [m]
BAR_SECONDS = 5.0


def one_run(setting: str, seed: int, extra=()) -> dict:
    """One five-box joint-space run: its metrics and its time."""
    overrides = [
        "task=pick_place",
        f"scene=pick_place_{setting}",
        "robot=kuka_iiwa14",
        "space=joint",
        f"promp.condition_on=[{','.join(map(str, BOXES))}]",
        f"seed={seed}",
        *extra,
    ]
    start = time.perf_counter()
    out = run(compose(*overrides, *QUIET))
    wall = time.perf_counter() - start
    m = out.metrics
    conditioning = out.stage.condition_seconds * len(out.stage.conditioned)
    boxes = {}
    for key, c in m["conditioned"].items():
        boxes[key] = {
            k: c.get(k)
            for k in (
                "collision_free_rate",
                "joint_limit_rate",
                "ee_goal_error",
                "ee_start_error",
                "jerk_ratio",
                "reachable",
                "best_clearance",
                "refined",
            )
        }
    return {
        "setting": setting.upper(),
        "seed": seed,
        "overrides": overrides,
        "collision_free_rate": m["collision_free_rate"],
        "joint_limit_rate": m["joint_limit_rate"],
        "ee_start_error": m["ee_start_error"],
        "kl_to_demos": m["kl_to_demos"],
        "jerk_ratio": m["jerk_ratio"],
        "iterations": m["iterations"],
        "status": m["status"],
        "wall_seconds": wall,
        "optimize_seconds": m["optimize_seconds"],
        "condition_seconds": conditioning,
        "other_seconds": wall - m["optimize_seconds"] - conditioning,
        "boxes": boxes,
    }


def checks(r: dict) -> list[str]:
    """The issue's bars for one run: the failures, named."""
    bad = []
    if r["ee_start_error"] > BAR_CM:
        bad.append(f"ee_start_error {r['ee_start_error']:.4f} m")
    if r["collision_free_rate"] < 0.99:
        bad.append(f"collision-free {r['collision_free_rate']:.3f}")
    if r["joint_limit_rate"] < 0.999:
        bad.append(f"joint-limit rate {r['joint_limit_rate']:.4f}")
    for key, b in r["boxes"].items():
        if b["reachable"] is False:
            continue  # reported, not judged
        for name in ("ee_goal_error", "ee_start_error"):
            if b[name] > BAR_CM:
                bad.append(f"{key} {name} {b[name]:.4f} m")
        if b["collision_free_rate"] < 0.95:
            bad.append(f"{key} collision-free {b['collision_free_rate']:.3f}")
    return bad


def _mm(v) -> str:
    return "-" if v is None else f"{1e3 * v:.2f}"


def main() -> None:
    torch.set_num_threads(1)
    print("warm-up run (imports) ...", flush=True)
    one_run("a", 0)
    runs = []
    for s in SETTINGS:
        for seed in SEEDS:
            print(f"setting {s.upper()}, seed {seed} ...", flush=True)
            runs.append({"design": "default", **one_run(s, seed)})
    for name, extra in DESIGNS.items():
        if not extra:
            continue
        for s in SETTINGS:
            print(f"{name}: setting {s.upper()}, seed 0 ...", flush=True)
            runs.append({"design": name, **one_run(s, 0, extra)})
    res = {"runs": runs, "machine": machine_info(), "source": source_fingerprint()}
    (HERE / "kuka_boxes.json").write_text(json.dumps(res, indent=1) + "\n")

    default = [r for r in runs if r["design"] == "default"]
    md = [
        "# The KUKA picks up the ball: all five boxes in joint space",
        "",
        "Written by `benchmarks/kuka_boxes.py` (single-threaded torch, default config unless "
        "named, 1000 samples per metric). Errors in mm; `reach.` is the clearance search's "
        "verdict at the box (best clearance of any posture found, mm), `ref.` whether the "
        "conditioned ProMP was re-optimised.",
        "",
        "## The optimised distribution",
        "",
        "| setting | seed | whole-arm c.-f. | joint-limit rate | EE start error [mm] | KL to "
        "demos | joint jerk ratio | iterations |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in default:
        md.append(
            f"| {r['setting']} | {r['seed']} | {r['collision_free_rate']:.3f} | "
            f"{r['joint_limit_rate']:.4f} | {_mm(r['ee_start_error'])} | "
            f"{r['kl_to_demos']:.1f} | {r['jerk_ratio']:.2f} | {r['iterations']} |"
        )
    md += [
        "",
        "## The ProMP conditioned on each box",
        "",
        "| setting | seed | box | whole-arm c.-f. | EE at the box [mm] | EE at the grasp "
        "[mm] | joint jerk ratio | reach. (best clearance [mm]) | ref. |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in default:
        for key, b in r["boxes"].items():
            jerk = "-" if b["jerk_ratio"] is None else f"{b['jerk_ratio']:.2f}"
            reach = "yes" if b["reachable"] else "**no**"
            md.append(
                f"| {r['setting']} | {r['seed']} | {key.split('_')[1]} | "
                f"{b['collision_free_rate']:.3f} | {_mm(b['ee_goal_error'])} | "
                f"{_mm(b['ee_start_error'])} | {jerk} | {reach} ({_mm(b['best_clearance'])}) | "
                f"{'yes' if b['refined'] else 'no'} |"
            )
    md += [
        "",
        "## Time of one run with five boxes [s]",
        "",
        "In-process `run` after a warm-up run (imports excluded); `other` is the IK of the "
        "demos and the metrics.",
        "",
        "| design | setting | seed | run | optimise | condition 5 boxes | other | "
        "whole-arm c.-f. | KL to demos | boxes failing a bar |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        failing = [c for c in checks(r) if c.startswith("box_")]
        md.append(
            f"| {r['design']} | {r['setting']} | {r['seed']} | {r['wall_seconds']:.1f} | "
            f"{r['optimize_seconds']:.1f} | {r['condition_seconds']:.1f} | "
            f"{r['other_seconds']:.1f} | {r['collision_free_rate']:.3f} | "
            f"{r['kl_to_demos']:.1f} | {len(failing)} |"
        )
    md += ["", "## Checks", ""]
    for r in default:
        bad = checks(r)
        md.append(
            f"- {r['setting']} seed {r['seed']}: "
            + ("all bars met" if not bad else "; ".join(bad))
            + f"; run {r['wall_seconds']:.1f} s "
            + ("<=" if r["wall_seconds"] <= BAR_SECONDS else ">")
            + f" {BAR_SECONDS:.0f} s"
        )
    unreachable = [
        f"{r['setting']} seed {r['seed']} {k}"
        for r in default
        for k, b in r["boxes"].items()
        if b["reachable"] is False
    ]
    md.append(
        "- out of reach (reported in metrics.json, not judged): "
        + (", ".join(unreachable) if unreachable else "none")
    )
    fastest = min(runs, key=lambda r: r["wall_seconds"])
    md += [
        f"- fastest run: {fastest['wall_seconds']:.1f} s ({fastest['design']}, setting "
        f"{fastest['setting']})",
        "",
        "```",
        json.dumps({"machine": res["machine"], "source": res["source"]}, indent=1),
        "```",
        "",
    ]
    (HERE / "kuka_boxes.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
