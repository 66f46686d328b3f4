"""Pick-and-place settings A-D x boxes 1-5 with the default config (issue 3, seed 4.3.3).

For every setting (conf/scene/pick_place_{a,b,c,d}.yaml) the default job is run the way
``experiments/optimize.py`` runs it -- the default task, optimizer, window (3/15), merge and
promp configs, seed 0 -- except that the ProMP is conditioned on all five boxes:

    demos -> d -> modified REPS (torch_demoopt.optimize) -> ProMP of the optimised
    distribution -> conditioned on box 1..5 -> metrics (torch_demoopt/metrics.py)

and then again with the scene read from a synthetic depth-camera point cloud of the same
setting (torch_demoopt/scene/depth_camera.py: default camera, seed 0; written to
outputs/pick_place_clouds/, then ``scene=from_point_cloud scene.path=...``). Collision rates
of the point-cloud runs are given twice: against the cloud's own distance field (what the
optimiser saw) and against the exact primitives (the ground truth).

Judged (issue 3): optimised collision_free_rate >= 0.99; every conditioned ProMP
collision_free_rate >= 0.95 and goal_error <= 0.01 m; setting A reproduces the demos
(small kl_to_demos). Nothing is tuned per setting.

Run: ``.venv/bin/python benchmarks/pick_place_table.py`` from the repo root (about 20 s).
Writes benchmarks/pick_place.md and benchmarks/pick_place.json; prints the checks.

``--consensus global`` (or ``average``) runs the same table with ``window.consensus`` set
instead of the default ``auto`` (which is ``average`` in task space) and writes
benchmarks/pick_place_<kind>.md and .json; the default files stay the default config. The
default table is run again in the same process and set beside it (collision-free rates,
KL, jerk), so both columns come from the same library code (about 40 s).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, markdown_table, source_fingerprint

from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.metrics import compute_metrics, conditioned_metrics
from torch_demoopt.optim.optimize import optimize
from torch_demoopt.pipeline import compose as compose_config
from torch_demoopt.pipeline.job import prepare
from torch_demoopt.promp.pipeline import run_promp_stage
from torch_demoopt.scene import Scene
from torch_demoopt.scene.depth_camera import DEFAULT_CAMERA, synthetic_scan
from torch_demoopt.scene.point_cloud import save_point_cloud
from torch_demoopt.scene.primitives import primitive_from_dict
from torch_demoopt.tasks import build_problem

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CONF = ROOT / "conf"
CLOUDS = ROOT / "outputs" / "pick_place_clouds"
SETTINGS = ("a", "b", "c", "d")
BOXES = [1, 2, 3, 4, 5]


def compose(overrides: list[str]):
    """The schema object of these overrides, checked (and window.consensus=auto resolved)
    as a run does it."""
    return prepare(compose_config(*overrides))[0]


def scan(setting: str) -> Path:
    """Synthetic depth-camera cloud of a setting's primitives (table + obstacles)."""
    conf = compose([f"scene=pick_place_{setting}"])
    prims = [primitive_from_dict(d, 3, index=i) for i, d in enumerate(conf.scene.obstacles)]
    pts = synthetic_scan(prims, DEFAULT_CAMERA, torch.Generator().manual_seed(0))
    return save_point_cloud(CLOUDS / f"pick_place_{setting}.ply", pts)


def run(setting: str, source: str, extra: tuple[str, ...] = ()) -> tuple[dict, list[dict]]:
    """One setting from one scene source; ``extra``: further overrides (the consensus)."""
    overrides = [f"scene=pick_place_{setting}", f"promp.condition_on={BOXES}", *extra]
    if source == "point_cloud":
        overrides = [
            "scene=from_point_cloud",
            f"scene.path={scan(setting)}",
            f"promp.condition_on={BOXES}",
            *extra,
        ]
    conf = compose(overrides)
    truth = Scene.from_config(
        compose([f"scene=pick_place_{setting}"]).scene.obstacles, 3, conf.scene.safety_radius
    )
    t0 = time.perf_counter()
    problem = build_problem(conf)
    build = time.perf_counter() - t0
    sdf, eps = problem.sdf, conf.scene.safety_radius
    result = optimize(
        problem.demo_dist,
        problem.reward_fn,
        conf.optimizer,
        conf.window,
        conf.merge,
        generator=torch.Generator().manual_seed(conf.seed),
    )
    m = compute_metrics(
        result.final,
        result.demos,
        sdf,
        eps,
        result.windows.T,
        result,
        torch.Generator().manual_seed(conf.seed + 1),
        demo_positions=problem.demos.positions,
    )
    dev = (result.final.mean - result.demos.mean).abs().amax(0)
    x = result.final.sample(1000, torch.Generator().manual_seed(conf.seed + 1))
    opt = {
        "setting": setting.upper(),
        "source": source,
        "consensus": conf.window.consensus,
        "scene_build_s": build,
        "collision_free": m["collision_free_rate"],
        "safety_free": m["safety_free_rate"],
        "collision_free_truth": float(collision_free(x, truth.analytic_sdf).double().mean()),
        "kl_to_demos": m["kl_to_demos"],
        "kl_initial": m["kl_to_demos_initial"],
        "dev_x": float(dev[0]),
        "dev_y": float(dev[1]),
        "dev_z": float(dev[2]),
        "jerk_ratio": m["jerk_ratio"],
        # issue 14: the variance of q over d's, averaged over all steps and DoFs
        "variance_kept": float((result.final.variance / result.demos.variance).mean()),
        "seconds": m["optimize_seconds"],
        "iterations": m["iterations"],
        "status": m["status"],
    }
    stage = run_promp_stage(result.final, result.demos, problem.goals, conf.promp)
    rows = []
    for box in BOXES:
        key = f"box_{box}"
        g = torch.Generator().manual_seed(conf.seed + 3)
        c = conditioned_metrics(
            stage.conditioned[key],
            stage.demos_conditioned[key],
            stage.goals[key],
            sdf,
            eps,
            result.final.T,
            g,
            conf.promp.samples,
            conf.promp.phase,
        )
        g = torch.Generator().manual_seed(conf.seed + 3)
        c_truth = conditioned_metrics(
            stage.conditioned[key],
            None,
            stage.goals[key],
            truth.analytic_sdf,
            eps,
            result.final.T,
            g,
            conf.promp.samples,
            conf.promp.phase,
        )
        rows.append(
            {
                "setting": setting.upper(),
                "source": source,
                "consensus": conf.window.consensus,
                "box": box,
                "demonstrated": box in conf.task.demo_boxes,
                "collision_free": c["collision_free_rate"],
                "safety_free": c["safety_free_rate"],
                "collision_free_truth": c_truth["collision_free_rate"],
                "goal_error": c["goal_error"],
                "kl_to_demos": c["kl_to_demos"],
                "jerk_ratio": c["jerk_ratio"],
                "end_std": c["end_std"],
            }
        )
    opt["condition_ms"] = 1e3 * stage.condition_seconds
    return opt, rows


def verdict(opt: list[dict], cond: list[dict]) -> list[str]:
    out = []
    for o in opt:
        ok = o["collision_free"] >= 0.99
        out.append(
            f"{o['source']} {o['setting']}: optimised collision_free {o['collision_free']:.3f} "
            f"{'>=' if ok else '<'} 0.99"
        )
    bad = [r for r in cond if r["collision_free"] < 0.95 or r["goal_error"] > 0.01]
    out.append(
        f"conditioned: {len(cond) - len(bad)}/{len(cond)} meet collision_free >= 0.95 and "
        "goal_error <= 0.01 m"
        + (
            ""
            if not bad
            else "; failing: "
            + ", ".join(
                f"{r['source']} {r['setting']} box {r['box']} ({r['collision_free']:.3f})"
                for r in bad
            )
        )
    )
    return out


def table(extra: tuple[str, ...] = ()) -> tuple[list[dict], list[dict]]:
    """All settings x both scene sources: (optimised rows, conditioned rows)."""
    opt_rows, cond_rows = [], []
    for source in ("primitives", "point_cloud"):
        for s in SETTINGS:
            o, c = run(s, source, extra)
            opt_rows.append(o)
            cond_rows += c
            print(
                f"{o['consensus']} {source} {s.upper()}: cf={o['collision_free']:.3f} "
                f"kl={o['kl_to_demos']:.1f} ({o['seconds']:.2f} s)",
                flush=True,
            )
    return opt_rows, cond_rows


def side_by_side(rows: list[dict], ref: list[dict], keys: tuple[str, ...], kind: str) -> list:
    """rows of the chosen consensus with the default's values of ``keys`` beside them."""
    ident = ("setting", "source", "box")
    out = []
    for r, d in zip(rows, ref, strict=True):
        assert all(r.get(k) == d.get(k) for k in ident)
        row = {k: r[k] for k in ident if k in r}
        for k in keys:
            row[f"{kind}_{k}"] = r[k]
            row[f"default_{k}"] = d[k]
        out.append(row)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--consensus",
        choices=("auto", "average", "global"),
        default="auto",
        help="window.consensus for every run (auto: the default config, pick_place.md)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    kind = args.consensus
    extra = () if kind == "auto" else (f"window.consensus={kind}",)
    opt_rows, cond_rows = table(extra)
    ref_opt, ref_cond = table() if extra else (None, None)
    opt_cols = [
        ("setting", "setting"),
        ("source", "scene from"),
        ("collision_free", "collision-free"),
        ("collision_free_truth", "c.-f. (true geometry)"),
        ("safety_free", "safety-free"),
        ("kl_to_demos", "KL to demos"),
        ("kl_initial", "KL initial"),
        ("dev_x", "max dev. mean x [m]"),
        ("dev_z", "max dev. mean z [m]"),
        ("dev_y", "max dev. mean y [m]"),
        ("jerk_ratio", "jerk ratio"),
        ("variance_kept", "variance kept (all steps)"),
        ("seconds", "optimise [s]"),
        ("iterations", "iterations"),
        ("condition_ms", "condition [ms]"),
    ]
    cond_cols = [
        ("setting", "setting"),
        ("source", "scene from"),
        ("box", "box"),
        ("demonstrated", "demonstrated"),
        ("collision_free", "collision-free"),
        ("collision_free_truth", "c.-f. (true geometry)"),
        ("safety_free", "safety-free"),
        ("goal_error", "goal error [m]"),
        ("kl_to_demos", "KL to demos given box"),
        ("jerk_ratio", "jerk ratio vs demos given box"),
        ("end_std", "end std [m]"),
    ]
    checks = verdict(opt_rows, cond_rows)
    title, config, name = "(default config)", "Default config", "pick_place"
    if extra:
        title = f"(`window.consensus={kind}`, otherwise the default config)"
        config = f"`window.consensus={kind}` (`--consensus {kind}`), otherwise the default config"
        name = f"pick_place_{kind}"
    md = [
        f"# Pick-and-place, settings A-D x boxes 1-5 {title}",
        "",
        f"Written by `benchmarks/pick_place_table.py`. {config} (task pick_place, window "
        "3/15, optimizer and merge defaults, promp defaults), seed 0; ProMP conditioned on each "
        "box. `scene from point_cloud`: the scene read from a synthetic depth-camera scan of the "
        "same setting (default camera, seed 0). `c.-f. (true geometry)`: collision-free rate of "
        "the same samples against the exact primitives. Conditioned `KL to demos given box` is "
        "KL(optimised ProMP given box, demos' ProMP given box) in nats; `max dev. mean`: "
        "largest deviation of the optimised mean from the demo mean over time.",
        "",
        "## Checks",
        "",
        *[f"- {c}" for c in checks],
        "",
        "## Optimised distribution",
        "",
        markdown_table(opt_rows, opt_cols),
        "",
        "## Conditioned ProMPs",
        "",
        markdown_table(cond_rows, cond_cols),
        "",
    ]
    extra_json = {}
    if extra:
        ref_checks = verdict(ref_opt, ref_cond)
        opt_keys = ("collision_free", "collision_free_truth", "kl_to_demos", "jerk_ratio")
        cond_keys = ("collision_free", "collision_free_truth")
        opt_cmp = side_by_side(opt_rows, ref_opt, opt_keys, kind)
        cond_cmp = side_by_side(cond_rows, ref_cond, cond_keys, kind)
        default_kind = ref_opt[0]["consensus"]
        heads = {
            "collision_free": "collision-free",
            "collision_free_truth": "c.-f. (true geometry)",
            "kl_to_demos": "KL to demos",
            "jerk_ratio": "jerk ratio",
        }

        def cmp_cols(keys, ident):
            cols = [(k, k) for k in ident]
            for k in keys:
                cols += [
                    (f"{kind}_{k}", f"{kind}: {heads[k]}"),
                    (f"default_{k}", f"default ({default_kind}): {heads[k]}"),
                ]
            return cols

        md += [
            f"## Beside the default config (`auto` = `{default_kind}`)",
            "",
            "The default table run again in the same process (the same library code; "
            "`pick_place.md` holds the default run of its own). Checks of the default: "
            + "; ".join(c for c in ref_checks if c.startswith("conditioned")),
            "",
            "### Optimised distribution",
            "",
            markdown_table(opt_cmp, cmp_cols(opt_keys, ("setting", "source"))),
            "",
            "### Conditioned ProMPs",
            "",
            markdown_table(cond_cmp, cmp_cols(cond_keys, ("setting", "source", "box"))),
            "",
        ]
        extra_json = {
            "consensus": kind,
            "default_optimised": ref_opt,
            "default_conditioned": ref_cond,
            "default_checks": ref_checks,
        }
    md += [
        "## Machine",
        "",
        "```",
        json.dumps({**machine_info(), **source_fingerprint()}, indent=1),
        "```",
        "",
    ]
    (HERE / f"{name}.md").write_text("\n".join(md))
    (HERE / f"{name}.json").write_text(
        json.dumps(
            {
                "optimised": opt_rows,
                "conditioned": cond_rows,
                "checks": checks,
                **extra_json,
                "machine": machine_info(),
                "source": source_fingerprint(),
            },
            indent=1,
        )
        + "\n"
    )
    print("\n".join(checks))


if __name__ == "__main__":
    main()
