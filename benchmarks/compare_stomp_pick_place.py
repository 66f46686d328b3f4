"""Our method against STOMP on pick-and-place, settings A-D (seed sections 3.2.1, 3.3.1, 4.3).

The pick-and-place half of the comparison of `benchmarks/compare_stomp.py` (the letter
half). The thesis states its two claims against STOMP -- the proposed method stays closer to
the demos and is smoother than STOMP with uncorrelated noise (Figs. 3.9, 3.15) -- for the
2-D letters only; this script checks whether they carry over to the 3-D task.

Problem: the library's own builder, `build_pick_place_problem`, on the Hydra config
composed from conf/ with ``scene=pick_place_<s>`` and nothing else (the default job: 9
synthetic demos to boxes 1, 3, 5, T = 15, D = 3 [m], d = `fit_trajectory_gaussian` with the
task's regularisation, the scene's 128^3 grid SDF of its primitives, `ObstacleReward`
weight 100 with safety radius 0.03 m). Settings B (wall), C (tall box on the demos to box
5), D (turned box in the table centre); A (table only, no obstacle) as a sanity row. Both
methods get the same problem.reward_fn and are scored on the same problem.sdf.

Methods, 10 seeds per setting (seed s: optimiser / STOMP generator s, metric samples
generator 1000 + s):

* **ours**: `optimize()` with the config's optimizer, window (3/15, coupled) and merge
  settings -- one run per seed, its final windows merged by chain (the default), average
  (eq. 3.25) and blend (the seed's pseudo code), each exactly what `optimize` with that
  merge.kind returns (`compare_stomp.run_ours_merges`). Reported for the merged
  distribution's mean trajectory and for 1000 samples of it.
* **STOMP** (`torch_demoopt.baselines.stomp`) with `StompConfig()` defaults (20 rollouts,
  100 iterations, noise std = 1 demo std per DoF averaged over time, h = 10, smoothness
  weight 1, start = demo mean, start and goal = the demo mean's first and last step, fixed):
  correlated noise and uncorrelated noise (the seed's Fig. 3.9 setting), plus the five
  ablations of the letter table (`compare_stomp.STOMP_VARIANTS`), carried over unchanged --
  the two "noise 0.25 / 0.3" variants were tuned on the letter, not here.

Metrics (mean +- standard deviation over the seeds), as in the letter table:

* collision-free: ours, the fraction of 1000 samples whose every point has SDF > 0
  (samples row) and 0/1 for the mean trajectory (mean row); STOMP, 0/1 per run.
* max deviation: max_t ||x_t - mu_d(t)|| [mm] of the (mean) trajectory.
* demo log-likelihood: log d(x) [nats] of the (mean) trajectory, the density of d over
  trajectories in metres (`TrajectoryGaussian.log_prob`); for ours also averaged over the
  samples.
* jerk: mean squared third difference along time [mm^2 / step^6] of the (mean)
  trajectory; for ours also over the 1000 samples.
* variance kept (ours): mean over DoFs and steps of var_q(t) / var_d(t) over all steps.
  The letter table's "far" variant (steps more than 2 S from every step whose demo mean is
  within the safety radius) is in the JSON only: with T = 15 and S = 3 it leaves the start
  and goal in B, nothing in D and every step in A and C (whose demo mean is never within
  the safety radius).
* time [s]: ours, the optimisation loop plus the row's merge; STOMP, its call.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/compare_stomp_pick_place.py`` from the
repo root (~1.5 minutes). Writes benchmarks/compare_stomp_pick_place.md and .json.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict
from pathlib import Path

import torch
from compare_stomp import (
    MERGE_KINDS,
    N_SAMPLES,
    STOMP_VARIANTS,
    _json_default,
    claims,
    fmt,
    jerk,
    machine_info,
    ours_rows,
    row_names,
    run_ours_merges,
    run_stomp,
    source_fingerprint,
    summarise,
    table,
)
from pick_place_table import compose

from torch_demoopt.baselines import trajectory_metrics
from torch_demoopt.costs import collision_free
from torch_demoopt.metrics import far_steps
from torch_demoopt.optim.windows import Windows
from torch_demoopt.scene import Scene
from torch_demoopt.tasks import build_problem

HERE = Path(__file__).resolve().parent

SETTINGS = ("a", "b", "c", "d")
OBSTACLE_SETTINGS = ("B", "C", "D")  # A has no obstacle: a sanity check, not a comparison
SEEDS = tuple(range(10))
MM = 1000.0  # metres -> millimetres for deviation and jerk
HEADLINE_STOMP = ("STOMP correlated", "STOMP uncorrelated")

COLUMNS = [
    ("collision_free", "collision-free"),
    ("max_deviation", "max dev [mm]"),
    ("demo_log_likelihood", "demo log-lik [nats]"),
    ("jerk", "jerk [mm²/step⁶]"),
    ("variance_kept_all", "var kept (all)"),
    ("seconds", "time [s]"),
]


def build_setting(setting: str) -> dict:
    """The default pick-and-place job of one setting (module docstring)."""
    conf = compose([f"scene=pick_place_{setting}"])
    problem = build_problem(conf)
    demos = problem.demo_dist
    layout = Windows.build(demos.T, conf.window.size, conf.window.stride)
    near = problem.sdf(demos.mean) <= conf.scene.safety_radius  # (T,)
    exact = Scene.from_config(conf.scene.obstacles, 3, conf.scene.safety_radius).analytic_sdf
    lo, hi = (
        torch.as_tensor(v, dtype=demos.mean.dtype)
        for v in (conf.scene.grid_lower, conf.scene.grid_upper)
    )

    def extra(x: torch.Tensor) -> dict:
        """(N, T, 3) -> collision-free against the exact primitives, and inside the grid."""
        inside = ((x >= lo) & (x <= hi)).all(-1).all(-1)  # (N,)
        return {
            "collision_free_exact": float(collision_free(x, exact).double().mean()),
            "inside_grid": float(inside.double().mean()),
        }

    return {
        "extra": extra,
        "conf": conf,
        "positions": problem.demos.positions,  # (K, T, 3) [m]
        "demos": demos,
        "reward": problem.reward_fn,
        "sdf": problem.sdf,
        "near": near,
        "far": far_steps(near, layout.size),
        "window_size": layout.size,
    }


def references(sc: dict) -> dict:
    demos, x, sdf = sc["demos"], sc["positions"], sc["sdf"]
    mean = trajectory_metrics(demos.mean, demos, sdf)
    y = demos.sample(N_SAMPLES, torch.Generator().manual_seed(1000))  # (n, T, 3)
    return {
        "demo mean": {
            "demo_log_likelihood": mean["demo_log_likelihood"],
            "jerk": mean["jerk"] * MM**2,
            "max_deviation": 0.0,
            "collision_free": mean["collision_free"],
        },
        f"demos (average over the {x.shape[0]})": {
            "demo_log_likelihood": float(demos.log_prob(x).mean()),
            "jerk": jerk(x) * MM**2,
            "max_deviation": float((x - demos.mean).norm(dim=-1).amax(-1).mean()) * MM,
            "collision_free": float(collision_free(x, sdf).double().mean()),
        },
        f"{N_SAMPLES} samples of d": {
            "demo_log_likelihood": float(demos.log_prob(y).mean()),
            "jerk": jerk(y) * MM**2,
            "collision_free": float(collision_free(y, sdf).double().mean()),
        },
    }


def run_setting(setting: str) -> dict:
    sc = build_setting(setting)
    conf = sc["conf"]
    keys = {k: "ours" if k == "chain" else f"ours, {k} merge" for k in MERGE_KINDS}
    runs: dict[str, list[dict]] = {keys[k]: [] for k in MERGE_KINDS}
    for seed in SEEDS:
        per_kind = run_ours_merges(
            sc["demos"],
            sc["reward"],
            sc["sdf"],
            sc["far"],
            seed,
            conf.optimizer,
            conf.window,
            conf.merge,
            unit=MM,
            extra=sc["extra"],
        )
        for kind in MERGE_KINDS:
            runs[keys[kind]].append(per_kind[kind])
    for name, cfg in STOMP_VARIANTS.items():
        runs[name] = [run_stomp(sc, cfg, seed, MM, sc["extra"]) for seed in SEEDS]
    summary = {}
    for kind in MERGE_KINDS:
        mean_name, sample_name = row_names(kind)
        summary[mean_name], summary[sample_name] = ours_rows(runs[keys[kind]])
    for name in STOMP_VARIANTS:
        summary[name] = summarise(runs[name])
    chain = runs["ours"]
    print(
        f"setting {setting.upper()}: ours chain samples collision-free "
        f"{summary[row_names('chain')[1]]['collision_free']['mean']:.3f}, "
        f"{sum(r['status'] == 'converged' for r in chain)}/{len(chain)} converged",
        flush=True,
    )
    return {
        "setting": setting.upper(),
        "near_steps": torch.nonzero(sc["near"]).flatten().tolist(),
        "far_steps": torch.nonzero(sc["far"]).flatten().tolist(),
        "window_size": sc["window_size"],
        "safety_radius": conf.scene.safety_radius,
        "obstacles": [dict(o) for o in conf.scene.obstacles],
        "summary": summary,
        "references": references(sc),
        "runs": runs,
        "statuses": {
            name: {s: sum(r.get("status") == s for r in rs) for s in {r.get("status") for r in rs}}
            for name, rs in runs.items()
        },
        "configs": {
            "optimizer": asdict(conf.optimizer),
            "window": asdict(conf.window),
            "merge": asdict(conf.merge),
        },
    }


def headline(results: list[dict]) -> str:
    """setting x (ours chain mean / samples, default STOMP correlated / uncorrelated)."""
    cols = [c for c in COLUMNS if c[0] != "seconds"]
    head = "| setting | method | " + " | ".join(h for _, h in cols) + " |"
    sep = "|---|---|" + "|".join("---" for _ in cols) + "|"
    rows = []
    for res in results:
        for name in (*row_names("chain"), *HEADLINE_STOMP):
            st = res["summary"][name]
            rows.append(
                f"| {res['setting']} | {name} | "
                + " | ".join(fmt(st.get(k)) for k, _ in cols)
                + " |"
            )
    return "\n".join([head, sep, *rows])


def _short(names: list[str]) -> str:
    return "; ".join(n.removeprefix("STOMP ") for n in names) or "none"


def claims_table(results: list[dict]) -> tuple[str, dict]:
    n = len(STOMP_VARIANTS)
    head = (
        "| setting | merge | closer to the demos than | mean smoother than | samples smoother "
        "than | vs uncorrelated STOMP: both claims (mean trajectory) |"
    )
    rows = [head, "|---|---|---|---|---|---|"]
    out: dict = {}
    for res in results:
        for kind in MERGE_KINDS:
            lines, c = claims(res["summary"], *row_names(kind))
            out[f"{res['setting']}/{kind}"] = {**c, "lines": lines}
            rows.append(
                f"| {res['setting']} | {kind} | {len(c['closer'])}/{n} ({_short(c['closer'])}) "
                f"| {len(c['smoother'])}/{n} ({_short(c['smoother'])}) "
                f"| {len(c['smoother_samples'])}/{n} ({_short(c['smoother_samples'])}) "
                f"| {'hold' if c['both_hold'] else 'do NOT hold'} |"
            )
    return "\n".join(rows), out


def verdict(results: list[dict], checked: dict) -> list[str]:
    """Plain statements over the obstacle settings B-D."""
    obst = [r for r in results if r["setting"] in OBSTACLE_SETTINGS]
    lines = []
    for kind in MERGE_KINDS:
        mean_name, sample_name = row_names(kind)
        for stomp_name in HEADLINE_STOMP:
            closer = [
                r["setting"]
                for r in obst
                if stomp_name in checked[f"{r['setting']}/{kind}"]["closer"]
            ]
            smoother = [
                r["setting"]
                for r in obst
                if stomp_name in checked[f"{r['setting']}/{kind}"]["smoother"]
            ]
            smoother_s = [
                r["setting"]
                for r in obst
                if stomp_name in checked[f"{r['setting']}/{kind}"]["smoother_samples"]
            ]
            lines.append(
                f"- {kind} merge vs {stomp_name}: closer to the demos in "
                f"{len(closer)}/{len(obst)} settings ({', '.join(closer) or 'none'}); mean "
                f"trajectory smoother in {len(smoother)}/{len(obst)} "
                f"({', '.join(smoother) or 'none'}); samples smoother in "
                f"{len(smoother_s)}/{len(obst)} ({', '.join(smoother_s) or 'none'})."
            )
    mean_name = row_names("chain")[0]
    for r in obst:
        c = checked[f"{r['setting']}/chain"]
        o = r["summary"][mean_name]
        missed = [
            f"{n} ({r['summary'][n]['max_deviation']['mean']:.0f} mm, "
            f"{r['summary'][n]['demo_log_likelihood']['mean']:.1f} nats)"
            for n in c["variants"]
            if n not in c["closer"]
        ]
        lines.append(
            f"- {r['setting']}, chain: not closer than {'; '.join(missed) or 'none'} — ours "
            f"{o['max_deviation']['mean']:.0f} mm, {o['demo_log_likelihood']['mean']:.1f} nats."
        )
    both = {
        kind: [r["setting"] for r in obst if checked[f"{r['setting']}/{kind}"]["both_hold"]]
        for kind in MERGE_KINDS
    }
    unc = checked[f"{obst[0]['setting']}/chain"]["uncorrelated"]
    lines += [
        "",
        "Against every STOMP with uncorrelated noise and no smoothing projection "
        f"({'; '.join(unc)}), both claims (closer *and* smoother mean trajectory) hold in: "
        + "; ".join(f"{kind} merge {', '.join(both[kind]) or 'no setting'}" for kind in MERGE_KINDS)
        + f" (of {', '.join(r['setting'] for r in obst)}).",
    ]
    return lines


def reading(results: list[dict]) -> list[str]:
    """What the tables say, with the numbers taken from them."""
    by = {r["setting"]: r for r in results}
    obst = [by[s] for s in OBSTACLE_SETTINGS if s in by]

    def mean(res: dict, row: str, key: str) -> float:
        return res["summary"][row][key]["mean"]

    def span(values, digits: int = 0) -> str:
        values = list(values)
        return f"{min(values):.{digits}f}-{max(values):.{digits}f}"

    def every(rows_a: str, rows_b: str, key: str) -> bool:
        """rows_a's mean below rows_b's in every obstacle setting."""
        return all(mean(r, rows_a, key) < mean(r, rows_b, key) for r in obst)

    refs = results[0]["references"]
    demos_ref = next(v for k, v in refs.items() if k.startswith("demos"))
    d_ref = next(v for k, v in refs.items() if k.endswith("samples of d"))
    chain_mean, chain_s = row_names("chain")
    avg_mean, avg_s = row_names("average")
    blend_mean, blend_s = row_names("blend")
    out = [
        "STOMP optimises one trajectory from the demo mean with the demo mean's start and "
        "goal. The demos go to three different boxes (a demo's largest deviation from "
        f"their mean is {demos_ref['max_deviation']:.0f} mm on average), so d is wide in x "
        "and STOMP's default noise (1 demo std per DoF) is large: default STOMP ends "
        f"{span(mean(r, n, 'max_deviation') for r in results for n in HEADLINE_STOMP)} mm "
        "from the demo mean in every setting, in A too, where there is nothing to avoid "
        "(its control cost straightens the path; uncorrelated noise roughens it).",
    ]
    if "C" in by and not by["C"]["near_steps"]:
        n025 = "STOMP correlated, w=0, noise 0.25"
        same = [r["max_deviation"] for r in by["C"]["runs"][n025]] == [
            r["max_deviation"] for r in by["A"]["runs"][n025]
        ]
        out.append(
            "In C the demo mean itself stays farther than the safety radius from the "
            "obstacle (only the demos to box 5 pass it): one trajectory near the demo mean "
            "already solves C"
            + (
                f", and {n025} returns exactly what it returns in A "
                f"({mean(by['C'], n025, 'max_deviation'):.1f} mm): it never meets the obstacle"
                if same
                else ""
            )
            + ". Ours has to move the distribution's mass off the obstacle, so its mean moves "
            f"({mean(by['C'], chain_mean, 'max_deviation'):.0f} mm)."
        )
    ratios = ", ".join(
        f"{r['setting']} {mean(r, chain_s, 'jerk') / d_ref['jerk']:.0f}x" for r in obst
    )
    out.append(
        f"Samples: d's own samples are {d_ref['jerk'] / demos_ref['jerk']:.0f}x rougher than "
        f"the 9 demos ({d_ref['jerk']:.0f} against {demos_ref['jerk']:.0f} mm²/step⁶; the "
        "fitted covariance's regularisation). Without an obstacle (A) ours' samples are "
        f"about as rough as d's ({mean(by['A'], chain_s, 'jerk'):.0f}); with one they are "
        f"rougher than d's by {ratios} (chain): "
        + (
            "rougher than STOMP-uncorrelated's single trajectory"
            if every("STOMP uncorrelated", chain_s, "jerk")
            else "compare STOMP-uncorrelated's single trajectory"
        )
        + f" ({span(mean(r, 'STOMP uncorrelated', 'jerk') for r in obst)}). Ours' *mean* "
        f"trajectory ({span(mean(r, chain_mean, 'jerk') for r in obst)}) is "
        + ("far smoother than that but " if every(chain_mean, "STOMP uncorrelated", "jerk") else "")
        + (
            "rougher than"
            if every("STOMP correlated", chain_mean, "jerk")
            else "not uniformly rougher than"
        )
        + f" STOMP-correlated's ({span(mean(r, 'STOMP correlated', 'jerk') for r in obst)})."
    )
    same_mean = all(
        abs(a["max_deviation"] - b["max_deviation"]) < 1e-6
        for r in results
        for a, b in zip(r["runs"]["ours"], r["runs"]["ours, average merge"], strict=True)
    )
    avg_worse = every(avg_s, chain_s, "demo_log_likelihood") and every(chain_s, avg_s, "jerk")
    blend_smoother_s = every(blend_s, chain_s, "jerk")
    blend_rougher_m = every(chain_mean, blend_mean, "jerk")
    out.append(
        "Merges: one optimisation per seed; chain and average give "
        + ("the same mean trajectory (to rounding)" if same_mean else "different means")
        + " and differ in the covariance. Average's band covariance, repaired to positive "
        "definite, gives "
        + (
            "rougher and less likely samples than chain in every obstacle setting; "
            if avg_worse
            else "samples that are not uniformly worse than chain's; "
        )
        + "in A, with no obstacle, its samples' log-lik is "
        f"{mean(by['A'], avg_s, 'demo_log_likelihood'):.0f} against "
        f"{mean(by['A'], chain_s, 'demo_log_likelihood'):.0f} nats for chain and it keeps "
        f"{mean(by['A'], avg_s, 'variance_kept_all'):.2f} of d's variance. Blend keeps less "
        "variance "
        f"({span(100 * mean(r, blend_s, 'variance_kept_all') for r in obst)} % of d's against "
        f"{span(100 * mean(r, chain_s, 'variance_kept_all') for r in obst)} % for chain), "
        + ("smoother samples, " if blend_smoother_s else "")
        + ("a rougher mean, " if blend_rougher_m else "")
        + "and costs "
        f"{mean(obst[0], blend_s, 'seconds') - mean(obst[0], chain_s, 'seconds'):.1f} s more "
        "per run."
    )
    out.append(
        f"Time: ours {span((mean(r, chain_s, 'seconds') for r in obst), 2)} s per run "
        "(chain) and returns a distribution; STOMP "
        f"{span((mean(r, n, 'seconds') for r in obst for n in STOMP_VARIANTS), 2)} s, one "
        "trajectory."
    )
    return out


def geometry_check(results: list[dict]) -> list[str]:
    """Grid SDF against the exact primitives, and how often trajectories leave the grid."""
    worst, where = 0.0, "none"
    left: dict[str, list[float]] = {}
    for res in results:
        for name, rs in res["runs"].items():
            for r in rs:
                for a, b in (
                    ("collision_free", "collision_free_exact"),
                    ("mean_collision_free", "mean_collision_free_exact"),
                ):
                    if b in r and abs(r[a] - r[b]) > worst:
                        worst, where = abs(r[a] - r[b]), f"{res['setting']} {name}"
                left.setdefault(name, []).append(1.0 - r["inside_grid"])
    leaving = [f"{name} {sum(v) / len(v):.2f}" for name, v in left.items() if sum(v) > 0]
    return [
        f"Collision-free against the exact primitives instead of the 128³ grid SDF: largest "
        f"difference of a run's rate {worst:.3f} ({where}).",
        "Fraction of runs (STOMP) or samples (ours) that leave the grid's box somewhere -- "
        "where the grid SDF continues as the border value plus the distance to the box, "
        "exact here because every obstacle lies inside the box: "
        + ("; ".join(leaving) or "none")
        + ".",
    ]


def main() -> None:
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    results = [run_setting(s) for s in SETTINGS]
    claims_md, checked = claims_table(results)
    lines = verdict(results, checked)
    geometry = geometry_check(results)
    elapsed = time.perf_counter() - t_start

    sections = []
    for res in results:
        refs = res["references"]
        (dm_name, dm), (dd_name, dd), (ds_name, ds) = refs.items()
        sections += [
            f"### Setting {res['setting']}",
            "",
            f"Steps whose demo mean is within the safety radius: {res['near_steps'] or 'none'}.",
            "",
            table(res["summary"], COLUMNS),
            "",
            f"References: {dm_name} — log-lik {dm['demo_log_likelihood']:.1f} nats, jerk "
            f"{dm['jerk']:.1f} mm²/step⁶, collision-free {dm['collision_free']:.0f}; "
            f"{dd_name} — log-lik {dd['demo_log_likelihood']:.1f} nats, jerk "
            f"{dd['jerk']:.1f} mm²/step⁶, max deviation from the mean "
            f"{dd['max_deviation']:.1f} mm, collision-free {dd['collision_free']:.2f}; "
            f"{ds_name} — log-lik {ds['demo_log_likelihood']:.1f} nats, jerk "
            f"{ds['jerk']:.1f} mm²/step⁶, collision-free {ds['collision_free']:.3f}.",
            "",
        ]
    conf0 = compose(["scene=pick_place_a"])
    md = [
        "# Ours vs STOMP on pick-and-place (benchmarks/compare_stomp_pick_place.py)",
        "",
        "The pick-and-place half of `benchmarks/compare_stomp.md`. Default pick-and-place job "
        "(`build_pick_place_problem` on the composed config with `scene=pick_place_<s>`): 9 "
        f"synthetic demos to boxes 1, 3, 5, T = {conf0.task.points}, window "
        f"{conf0.window.size}, optimizer and merge defaults, grid SDF (128³) of the "
        f"setting's primitives, safety radius {conf0.scene.safety_radius:g} m, "
        f"ObstacleReward weight {conf0.scene.obstacle_weight:g}; both methods get the same "
        f"reward and are scored on the same SDF. {len(SEEDS)} seeds per setting; mean ± std "
        "over seeds. Ours: one optimisation per seed, its final windows merged by chain (the "
        "default, rows 'ours (...)'), average and blend; collision-free of the mean row = 0/1 "
        f"per seed, of the samples row = fraction of {N_SAMPLES} samples. STOMP: "
        "`StompConfig()` defaults unless named (start and goal = the demo mean's, fixed); "
        "the ablations are the letter table's, not re-tuned here; collision-free = 0/1 per "
        "run. Lengths in mm (trajectories are in m), log-likelihoods of the density over "
        "trajectories in m. A has no obstacle (table only): a sanity check.",
        "",
        "## Headline (chain merge, default STOMP)",
        "",
        headline(results),
        "",
        "## All rows",
        "",
        *sections,
        "## Reading the tables",
        "",
        *[f"- {g}" for g in reading(results) + geometry],
        "",
        "## The thesis' claims, checked",
        "",
        "The thesis makes these claims for the 2-D letters (Figs. 3.9, 3.15), not for "
        "pick-and-place; here they are checked on the 3-D task. 'Closer' = smaller max "
        "deviation *and* higher demo log-likelihood of the mean trajectory; 'smoother' = "
        "lower jerk (of ours' mean trajectory, or of its samples, against STOMP's "
        "trajectory); counts are over the 7 STOMP rows, means over seeds.",
        "",
        claims_md,
        "",
        "Over the obstacle settings B, C, D:",
        "",
        *lines,
        "",
        f"Total runtime {elapsed:.0f} s on {platform.processor() or 'this CPU'} "
        f"({torch.get_num_threads()} torch thread).",
        "",
    ]
    (HERE / "compare_stomp_pick_place.md").write_text("\n".join(md))
    out = {
        "settings": {r["setting"]: r for r in results},
        "seeds": list(SEEDS),
        "stomp_configs": {k: asdict(v) for k, v in STOMP_VARIANTS.items()},
        "claims": checked,
        "verdict": lines,
        "geometry_check": geometry,
        "seconds_total": elapsed,
        "machine": machine_info(),
        "source": source_fingerprint(),
    }
    (HERE / "compare_stomp_pick_place.json").write_text(
        json.dumps(out, indent=1, allow_nan=False, default=_json_default)
    )
    print()
    print(headline(results))
    print()
    print(claims_md)
    print()
    print("\n".join(lines))
    print(f"\nwrote {HERE / 'compare_stomp_pick_place.md'} and .json in {elapsed:.0f} s")


if __name__ == "__main__":
    main()
