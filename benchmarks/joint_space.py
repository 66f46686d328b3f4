"""Joint space with whole-arm collision (issue 4): KUKA pick-and-place A-D, the planar letter
arm, and forward-kinematics throughput.

- **KUKA LBR iiwa 14, settings A-D, joint space, default config** (``task=pick_place
  scene=pick_place_<s> robot=kuka_iiwa14 space=joint``; the task's standard base placement,
  tasks/joint.py; nothing tuned per setting): whole-arm ``collision_free_rate`` (every
  sphere of every link at every step, 1000 samples cut at the limits),
  ``joint_limit_rate`` (uncut samples), end-effector metrics, and the ProMP stage
  (default ``promp.condition_on=[4]``: box 4, never demonstrated): ``ee_goal_error`` and
  whole-arm collision-free rate of the conditioned ProMP. Optimisation seconds are
  `optimize()`'s own wall time without the experiment's per-iteration logging; target
  <= 2 s per setting. Beside it the same setting in task space + IK (``space=task``):
  the task-space rates and the whole-arm collision-free rate of its IK'd samples.
- **Planar 2-link arm, LASA heee**, default letter config: joint space (``robot=
  planar_2link space=joint``) and task space + IK (``robot=planar_2link``).
- **FK throughput**: configurations per second of the pipeline's FK (`ChainFK`, all 9 link
  poses of the iiwa, float64) and of pytorch-kinematics alone
  (``forward_kinematics_tensor`` of the same chain, all frames), for batches of 1 000,
  10 000 and 100 000 random configurations, median of 7 after a warm-up; plus the whole
  reward path (FK + 20 sphere centres + distance field) of one optimisation batch.

Single-threaded torch. Run from the repository root:
``.venv/bin/python benchmarks/joint_space.py`` (about 2 minutes). Writes
benchmarks/joint_space.json and benchmarks/joint_space.md.

``--planar-seeds`` runs only the seed spread of the 2-link letter arm instead: the 10 shapes
in joint space with the default consensus (``global``), as in the shapes table here, for
``seed`` = 0-4 (the config seed: the optimiser's generator k and the metric samples' k + 1;
the demos' IK comes out the same for every seed), and writes benchmarks/planar_seeds.md and
benchmarks/planar_seeds.json (about 4 minutes: 50 runs of ~4.5 s).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, source_fingerprint
from pick_place_table import compose

from torch_demoopt.costs.joint_limits import clip_to_limits, joint_limit_rate
from torch_demoopt.costs.robot_obstacle import robot_collision_free
from torch_demoopt.pipeline import compose as compose_config
from torch_demoopt.pipeline import run
from torch_demoopt.robots import (
    IIWA14_SPHERES,
    IIWA14_URDF,
    KinematicChain,
    RobotSpheres,
)
from torch_demoopt.tasks import build_joint_task, build_problem
from torch_demoopt.tasks.robot_setup import DEFAULT_BASES

HERE = Path(__file__).resolve().parent
SEEDS = (0, 1, 2, 3, 4)
TARGET_SECONDS = 2.0
BATCHES = (1_000, 10_000, 100_000)


QUIET = ("logger.figures=false", "logger.tensorboard=false", "logger.progress=false")


def _run_joint(overrides: list[str]) -> dict:
    """One joint-space job as the CLI runs it (`torch_demoopt.run`), plus the whole-arm
    collision-free rate of the IK'd demos' distribution before optimising."""
    out = run(compose_config(*overrides, *QUIET))
    prob = out.joint.joint
    before = prob.evaluate(prob.demo_dist, 1000, torch.Generator().manual_seed(out.config.seed + 1))
    return {
        "overrides": overrides,
        "spheres": len(prob.spheres),
        "elbow": getattr(out.joint.setup.robot, "elbow", None),  # the planar arm's IK branch
        "demos_collision_free_rate": before["collision_free_rate"],
        **{k: v for k, v in out.metrics.items() if k != "warnings"},
    }


def _run_task_ik(overrides: list[str]) -> dict:
    """One task-space job with a robot (`torch_demoopt.run`): IK of the optimised samples."""
    out = run(compose_config(*overrides, *QUIET))
    m, arm = out.metrics, out.extra["robot"]
    # the same whole-arm test on 1000 samples would need 1000 IKs; 100 (robot.ik_samples)
    return {
        "overrides": overrides,
        **{k: v for k, v in m.items() if k != "warnings" and not isinstance(v, dict)},
        # measured, not assumed: the IK'd samples within the joint limits at every step
        "ik_joint_limit_rate": joint_limit_rate(arm["ik_samples_q"], arm["lower"], arm["upper"]),
    }


def _median_seconds(fn, repeat: int = 7) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _letter_joint_overrides(shape: str) -> list[str]:
    """The 2-link arm in joint space on a shape's standard letter scene (circle r = 3 mm on
    the demo mean at t = 15)."""
    from evaluate_letters import letter_scene

    c = letter_scene(shape)["center"].tolist()
    obstacle = f"scene.obstacles=[{{kind: circle, center: [{c[0]:.4f}, {c[1]:.4f}], radius: 3}}]"
    return ["task=letter", f"task.shape={shape}", "robot=planar_2link", "space=joint", obstacle]


def letter_shapes_joint() -> dict:
    """The 2-link arm on the 10 LASA shapes of the standard letter scene, joint space, the
    default config (the window consensus only applies to optimizer=gaussian):
    shape -> metrics."""
    from evaluate_letters import SHAPES

    out = {}
    for shape in SHAPES:
        out[shape] = _run_joint(_letter_joint_overrides(shape))
        print(f"{shape}: whole-arm c.-f. {out[shape]['collision_free_rate']:.3f}", flush=True)
    return out


def letter_seeds_joint() -> dict:
    """The same 10 shapes with the joint-space default consensus (global) for every seed in
    SEEDS: shape -> list over the seeds of the metrics."""
    from evaluate_letters import SHAPES

    out = {}
    for shape in SHAPES:
        base = [*_letter_joint_overrides(shape), "window.consensus=global"]
        out[shape] = []
        for k in SEEDS:
            t0 = time.perf_counter()
            r = _run_joint([*base, f"seed={k}"])
            r["seed"], r["run_seconds"] = k, time.perf_counter() - t0
            out[shape].append(r)
            print(
                f"{shape} seed {k}: whole-arm c.-f. {r['collision_free_rate']:.3f} "
                f"({r['status']}, {r['run_seconds']:.1f} s)",
                flush=True,
            )
    return out


def planar_seeds_main() -> None:
    """``--planar-seeds``: the seed spread of the 2-link letter arm -> planar_seeds.md/.json."""
    start = source_fingerprint()  # after the imports: the code that runs
    t0 = time.perf_counter()
    runs = letter_seeds_joint()
    total = time.perf_counter() - t0
    source = source_fingerprint()
    same = all(start.get(k) == source.get(k) for k in ("sources_sha256", "git_head"))
    changed = (
        []
        if same
        else [
            f"**The library changed during the run**: at the start sources_sha256 "
            f"{start['sources_sha256']}, git HEAD {start.get('git_head')}, dirty "
            f"{start.get('dirty_library_files')}; the numbers are from the start's code.",
            "",
        ]
    )
    keep = (
        "seed",
        "collision_free_rate",
        "safety_free_rate",
        "ee_collision_free_rate",
        "joint_limit_rate",
        "kl_to_demos",
        "jerk_ratio",
        "ee_jerk_ratio",
        "elbow",
        "status",
        "iterations",
        "optimize_seconds",
        "run_seconds",
    )
    counts = [
        sum(runs[shape][i]["collision_free_rate"] >= 0.99 for shape in runs)
        for i in range(len(SEEDS))
    ]
    res = {
        "seeds": list(SEEDS),
        "consensus": "global",
        "bar": 0.99,
        "shapes_at_bar_per_seed": dict(zip(SEEDS, counts, strict=True)),
        "runs": {shape: [{k: r.get(k) for k in keep} for r in rs] for shape, rs in runs.items()},
        "overrides": {shape: rs[0]["overrides"] for shape, rs in runs.items()},
        "total_seconds": total,
        "machine": machine_info(),
        "source": source,
        **({} if same else {"source_at_start": start}),
    }
    (HERE / "planar_seeds.json").write_text(json.dumps(res, indent=1) + "\n")

    def cell(r: dict, key: str, fmt: str = "{:.3f}") -> str:
        mark = "" if r["status"] in ("max_iterations", "converged") else f" ({r['status']})"
        return _f(r[key], fmt) + mark

    seed_heads = " | ".join(f"seed {k}" for k in SEEDS)
    sep = "|---|" + "---|" * len(SEEDS)
    md = [
        f"# Planar 2-link arm, 10 LASA shapes, joint space: seeds {SEEDS[0]}-{SEEDS[-1]}",
        "",
        "Written by `benchmarks/joint_space.py --planar-seeds` (single-threaded torch). The "
        "setup of the shapes table in `joint_space.md`: each shape's standard letter scene "
        "(circle r = 3 mm on the demo mean at t = 15, safety radius 1 mm), `robot=planar_2link "
        "space=joint`, the arm's standard base, default config (`window.consensus=global` is "
        "passed too; only optimizer=gaussian uses it); `seed=k` seeds the optimiser (generator "
        "k) and the 1000 metric samples (generator k + 1); the demos' IK is the same for every "
        "seed. Seed 0 is the shapes table of `joint_space.md`. A run whose status is not "
        "`max_iterations`/`converged` is marked with it (`infeasible`: not one penalty-free "
        "rollout in the last iterations).",
        "",
        "## Shapes at whole-arm collision-free >= 0.99",
        "",
        "| | " + seed_heads + " |",
        sep,
        "| shapes (of 10) | " + " | ".join(str(c) for c in counts) + " |",
        "",
        "IK branch of each shape (`robot.elbow: auto`, by the whole-arm cost of the IK'd demos;"
        " the same at every seed): "
        + ", ".join(f"{shape} {rs[0]['elbow']}" for shape, rs in runs.items())
        + ".",
        "",
        *[
            line
            for title, key, fmt in (
                ("Whole-arm collision-free rate", "collision_free_rate", "{:.3f}"),
                ("End-effector collision-free rate", "ee_collision_free_rate", "{:.3f}"),
                ("Joint-limit rate", "joint_limit_rate", "{:.3f}"),
                ("KL to demos [nats]", "kl_to_demos", "{:.0f}"),
                ("Joint jerk ratio", "jerk_ratio", "{:.2f}"),
                ("End-effector jerk ratio", "ee_jerk_ratio", "{:.2f}"),
            )
            for line in (
                f"## {title}",
                "",
                "| shape | " + seed_heads + " |",
                sep,
                *[
                    f"| {shape} | " + " | ".join(cell(r, key, fmt) for r in rs) + " |"
                    for shape, rs in runs.items()
                ],
                "",
            )
        ],
        f"{len(SEEDS) * len(runs)} runs in {total:.0f} s (optimise "
        f"{sum(r['optimize_seconds'] for rs in runs.values() for r in rs):.0f} s of it).",
        "",
        *changed,
        "```",
        json.dumps({**machine_info(), **source}, indent=1),
        "```",
        "",
    ]
    (HERE / "planar_seeds.md").write_text("\n".join(md))
    print("\n".join(md))


def fk_throughput() -> dict:
    chain = KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")
    pk_chain = chain.pk_chain
    lo, hi = chain.limits
    rows = []
    for B in BATCHES:
        g = torch.Generator().manual_seed(B)
        q = lo + (hi - lo) * torch.rand(B, 7, generator=g, dtype=torch.float64)
        with torch.no_grad():
            ours = _median_seconds(lambda q=q: chain.kernel(q))
            ref = _median_seconds(lambda q=q: pk_chain.forward_kinematics_tensor(q))
        rows.append(
            {
                "batch": B,
                "chainfk_seconds": ours,
                "pytorch_kinematics_seconds": ref,
                "chainfk_configs_per_s": B / ours,
                "pytorch_kinematics_configs_per_s": B / ref,
            }
        )
    # one reward evaluation of the KUKA optimisation: 200 samples x 15 steps
    conf = compose(["scene=pick_place_d", "robot=kuka_iiwa14", "space=joint"])
    task = build_problem(conf)
    prob = build_joint_task(conf, task).joint
    u = prob.demo_dist.sample(conf.optimizer.samples, torch.Generator().manual_seed(0))
    spheres = RobotSpheres(chain, IIWA14_SPHERES)
    qq = clip_to_limits(prob.normalization.to_joint(u), prob.lower, prob.upper)
    with torch.no_grad():
        reward = _median_seconds(lambda: prob.reward_fn(u), repeat=21)
        centres = _median_seconds(lambda: spheres.centers(qq), repeat=21)
        check = _median_seconds(
            lambda: robot_collision_free(qq, prob.spheres, prob.base.sdf_in_base(prob.sdf)),
            repeat=21,
        )
    n_cfg = u.shape[0] * u.shape[1]
    return {
        "batches": rows,
        "reward_batch_configs": n_cfg,
        "reward_ms": 1e3 * reward,
        "sphere_centres_ms": 1e3 * centres,
        "collision_check_ms": 1e3 * check,
    }


def _f(v, fmt="{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--planar-seeds",
        action="store_true",
        help="only the 2-link letter arm over seeds 0-4 -> planar_seeds.md/.json",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.planar_seeds:
        planar_seeds_main()
        return
    kuka, kuka_task = {}, {}
    for s in "abcd":
        base = ["task=pick_place", f"scene=pick_place_{s}", "robot=kuka_iiwa14"]
        print(f"KUKA setting {s.upper()} ...", flush=True)
        kuka[s] = _run_joint([*base, "space=joint"])
        kuka_task[s] = _run_task_ik(base)
    spread = {}
    for s in "bcd":  # the seed spread of the obstacle settings (A has nothing to avoid)
        print(f"KUKA setting {s.upper()}, seeds {SEEDS} ...", flush=True)
        base = ["task=pick_place", f"scene=pick_place_{s}", "robot=kuka_iiwa14", "space=joint"]
        runs = [_run_joint([*base, f"seed={k}"]) for k in SEEDS]
        keys = (
            "collision_free_rate",
            "joint_limit_rate",
            "kl_to_demos",
            "jerk_ratio",
            "optimize_seconds",
        )
        spread[s] = {key: [r[key] for r in runs] for key in keys}
    print("letter ...", flush=True)
    letter = {
        "joint": _run_joint(["task=letter", "robot=planar_2link", "space=joint"]),
        "task_ik": _run_task_ik(["task=letter", "robot=planar_2link"]),
    }
    print("letters in joint space ...", flush=True)
    letters_joint = letter_shapes_joint()
    print("FK throughput ...", flush=True)
    fk = fk_throughput()
    res = {
        "kuka_joint": kuka,
        "kuka_task_ik": kuka_task,
        "kuka_joint_seeds": {"seeds": list(SEEDS), **spread},
        "letter": letter,
        "letters_joint": letters_joint,
        "fk": fk,
        "bases": {k: {"position": p, "rpy": r} for k, (p, r) in DEFAULT_BASES.items()},
        "kuka_base": list(compose(["task=pick_place", "robot=kuka_iiwa14"]).robot.base),
        "target_seconds": TARGET_SECONDS,
        "machine": machine_info(),
        "source": source_fingerprint(),
    }
    (HERE / "joint_space.json").write_text(json.dumps(res, indent=1) + "\n")

    kuka_conf = compose(["task=pick_place", "robot=kuka_iiwa14", "space=joint"])
    px, py, pz = kuka_conf.robot.base  # conf/robot/kuka_iiwa14.yaml
    (_, _, yaw) = DEFAULT_BASES["pick_place"][1]
    (lx, ly), (lyaw,) = DEFAULT_BASES["letter"]
    md = [
        "# Joint space: whole-arm collision, joint limits, IK",
        "",
        "Written by `benchmarks/joint_space.py` (single-threaded torch, default config, seed 0,"
        " metrics over 1000 samples).",
        "",
        f"KUKA base (conf/robot/kuka_iiwa14.yaml): ({px}, {py}, {pz}) m, yaw {yaw:.4f} rad: in"
        f" front of the table on a {pz} m pedestal, facing the boxes. Planar arm (100 + 100 mm"
        " links, IK branch by whole-arm clearance, `robot.elbow: auto`) base: "
        f"({lx}, {ly}) mm, yaw {lyaw:.4f} rad.",
        "",
        "## KUKA iiwa 14, pick-and-place, joint space (all 20 spheres)",
        "",
        "| setting | demos whole-arm c.-f. | whole-arm c.-f. | safety-free | joint-limit rate |"
        " EE c.-f. | EE max dev. mean [m] | EE start error [m] | EE end error [m] |"
        " box 4: EE goal error [m] | box 4: EE start error [m] | box 4: whole-arm c.-f. |"
        " joint jerk ratio | box 4: joint jerk ratio | KL to demos | optimise [s] | <= 2 s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    checks = []
    for s, m in kuka.items():
        c = m.get("conditioned", {}).get("box_4", {})
        ok_t = m["optimize_seconds"] <= TARGET_SECONDS
        md.append(
            f"| {s.upper()} | {_f(m['demos_collision_free_rate'])} | "
            f"{_f(m['collision_free_rate'])} | {_f(m['safety_free_rate'])} | "
            f"{_f(m['joint_limit_rate'])} | {_f(m['ee_collision_free_rate'])} | "
            f"{_f(m['ee_mean_max_deviation'])} | {_f(m['ee_start_error'])} | "
            f"{_f(m['ee_end_error'])} | {_f(c.get('ee_goal_error'), '{:.2e}')} | "
            f"{_f(c.get('ee_start_error'))} | {_f(c.get('collision_free_rate'))} | "
            f"{_f(m['jerk_ratio'], '{:.2f}')} | {_f(c.get('jerk_ratio'), '{:.2f}')} | "
            f"{_f(m['kl_to_demos'], '{:.1f}')} | {m['optimize_seconds']:.2f} | "
            f"{'yes' if ok_t else 'no'} |"
        )
        checks.append(
            f"- {s.upper()}: whole-arm collision_free {m['collision_free_rate']:.3f} "
            f"{'>=' if m['collision_free_rate'] >= 0.99 else '<'} 0.99; joint_limit_rate "
            f"{m['joint_limit_rate']:.3f} {'>=' if m['joint_limit_rate'] >= 0.999 else '<'} "
            f"0.999; optimise {m['optimize_seconds']:.2f} s "
            f"{'<=' if ok_t else '>'} {TARGET_SECONDS} s"
        )
    md += [
        "",
        f"Over seeds {SEEDS[0]}-{SEEDS[-1]} (the optimiser's generator; everything else as above):",
        "",
        "| setting | whole-arm c.-f. mean | min | max | joint-limit rate mean | min |"
        " runs meeting both bars | joint jerk ratio max | optimise [s] mean |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s, v in spread.items():
        cf, jl = v["collision_free_rate"], v["joint_limit_rate"]
        both = sum(c >= 0.99 and j >= 0.999 for c, j in zip(cf, jl, strict=True))
        md.append(
            f"| {s.upper()} | {statistics.mean(cf):.3f} | {min(cf):.3f} | {max(cf):.3f} | "
            f"{statistics.mean(jl):.4f} | {min(jl):.4f} | {both}/{len(cf)} | "
            f"{max(v['jerk_ratio']):.2f} | {statistics.mean(v['optimize_seconds']):.2f} |"
        )
    md += [
        "",
        "## The same settings in task space + IK (seed Fig. 3.18)",
        "",
        "| setting | EE c.-f. (task space) | max dev. mean [m] | IK max error [m] |"
        " IK reachable | whole-arm c.-f. of IK'd samples | IK'd mean whole-arm c.-f. |"
        " optimise [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s, m in kuka_task.items():
        md.append(
            f"| {s.upper()} | {_f(m['collision_free_rate'])} | {_f(m['mean_max_deviation'])} | "
            f"{_f(m['ik_max_error'], '{:.2e}')} | {_f(m['ik_reachable_rate'])} | "
            f"{_f(m['arm_collision_free_rate'])} | {_f(m['arm_mean_collision_free'], '{:.0f}')} "
            f"| {m['optimize_seconds']:.2f} |"
        )
    lj, lt = letter["joint"], letter["task_ik"]
    md += [
        "",
        "## Planar 2-link arm, LASA heee (letter_default scene)",
        "",
        "| space | whole-arm c.-f. | EE c.-f. | joint-limit rate | EE max dev. mean [mm] |"
        " EE var. ratio far | IK max error [mm] | KL to demos | optimise [s] |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| joint | {_f(lj['collision_free_rate'])} | {_f(lj['ee_collision_free_rate'])} | "
        f"{_f(lj['joint_limit_rate'])} | {_f(lj['ee_mean_max_deviation'])} | "
        f"{_f(lj['ee_variance_ratio_far'])} | {_f(lj['ik_max_error'], '{:.1e}')} | "
        f"{_f(lj['kl_to_demos'], '{:.1f}')} | {lj['optimize_seconds']:.2f} |",
        f"| task + IK | {_f(lt['arm_collision_free_rate'])} (IK'd samples) | "
        f"{_f(lt['collision_free_rate'])} | {_f(lt['ik_joint_limit_rate'])} (IK'd samples) | "
        f"{_f(lt['mean_max_deviation'])} | {_f(lt['variance_ratio_far'])} | "
        f"{_f(lt['ik_max_error'], '{:.1e}')} | {_f(lt['kl_to_demos'], '{:.1f}')} | "
        f"{lt['optimize_seconds']:.2f} |",
        "",
        "## Planar 2-link arm, 10 LASA shapes, joint space (standard letter scene)",
        "",
        "Circle r = 3 mm on each shape's demo mean at t = 15, safety radius 1 mm, the arm's "
        "standard base, default config. Whole-arm collision-free rate (every sphere of both "
        "links), end-effector collision-free rate, KL to the demos, joint jerk ratio, the "
        "optimisation's seconds.",
        "",
        "| shape | elbow | whole-arm c.-f. | EE c.-f. | KL | joint jerk ratio | EE jerk ratio |"
        " optimise [s] |",
        "|---|---|---|---|---|---|---|---|",
        *[
            f"| {shape} | {r['elbow']} | {_f(r['collision_free_rate'])} | "
            f"{_f(r['ee_collision_free_rate'])} | {_f(r['kl_to_demos'], '{:.0f}')} | "
            f"{_f(r['jerk_ratio'], '{:.2f}')} | {_f(r['ee_jerk_ratio'], '{:.2f}')} | "
            f"{r['optimize_seconds']:.1f} |"
            for shape, r in letters_joint.items()
        ],
        "",
        "Shapes at whole-arm collision-free >= 0.99: "
        f"{sum(r['collision_free_rate'] >= 0.99 for r in letters_joint.values())}/10.",
        "",
        "## Forward kinematics of the iiwa (all link poses, float64)",
        "",
        "| batch | ChainFK [configs/s] | pytorch-kinematics [configs/s] | ChainFK [ms] |"
        " pytorch-kinematics [ms] | speed-up |",
        "|---|---|---|---|---|---|",
    ]
    for r in fk["batches"]:
        md.append(
            f"| {r['batch']} | {r['chainfk_configs_per_s']:.3g} | "
            f"{r['pytorch_kinematics_configs_per_s']:.3g} | {1e3 * r['chainfk_seconds']:.2f} | "
            f"{1e3 * r['pytorch_kinematics_seconds']:.2f} | "
            f"{r['pytorch_kinematics_seconds'] / r['chainfk_seconds']:.1f}x |"
        )
    md += [
        "",
        f"One reward call of the KUKA optimisation ({fk['reward_batch_configs']} configurations:"
        f" FK, 20 sphere centres, grid distance field, joint-limit penalty): "
        f"{fk['reward_ms']:.2f} ms; sphere centres alone {fk['sphere_centres_ms']:.2f} ms; "
        f"whole-arm collision check {fk['collision_check_ms']:.2f} ms.",
        "",
        "## Checks",
        "",
        *checks,
        "",
        "```",
        json.dumps({**machine_info(), **source_fingerprint()}, indent=1),
        "```",
        "",
    ]
    (HERE / "joint_space.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
