"""Our method against STOMP on the standard letter scene (seed sections 3.2.1, 3.3.1).

The thesis claims (Figs. 3.9, 3.15) that the proposed method stays closer to the demos than
STOMP and is smoother than STOMP with uncorrelated noise. This script measures both.

Scene: LASA heee resampled to T = 41 (`load_lasa("heee", 41)`), d =
`fit_trajectory_gaussian` (default "smooth" regularisation); one circle of radius 3 [mm]
centred on the demo mean at t = 15; safety radius 1 [mm]; `ObstacleReward` weight 100 on the
scene's *analytic* SDF. Both methods get the same reward callable.

Methods, 10 seeds each (seed s: optimiser generator s, metric samples generator 1000 + s):

* **ours**: `optimize()` with the dataclass defaults (B = 1, window 11, coupled, chain
  merge, 200 samples, 100 iterations). Reported for the merged distribution's mean
  trajectory and for 1000 samples of it. Each merge (`merge.kind` = chain, the default,
  average and blend): one optimisation per seed whose final windows
  (`OptimizationResult.windows`) are merged three ways with `merge_windows`; the blend
  merge draws from the optimiser's generator right after `optimize` returns, exactly as
  `optimize(merge=MergeConfig("blend"))` would, so every row is what that config returns.
* **STOMP** (`torch_demoopt.baselines.stomp`), defaults (20 rollouts, 100 iterations,
  noise std = 1 demo std, h = 10, smoothness weight 1, demo mean as the start):
  correlated noise (R^{-1}, the paper) and uncorrelated noise (the seed's Fig. 3.9 setting);
  plus two ablations with smoothness weight 0 (no control cost): correlated, and
  uncorrelated (nothing at all asks for smoothness, the strictest reading of Fig. 3.9), and
  uncorrelated noise with STOMP's smoothing projection M of the update kept.

Metrics (mean +- standard deviation over the seeds):

* collision-free: ours, the fraction of 1000 samples whose every point has SDF > 0 (and,
  separately, whether the mean trajectory is collision-free); STOMP, 0/1 per run.
* max deviation: max_t ||x_t - mu_d(t)|| [mm] of the (mean) trajectory.
* demo log-likelihood: log d(x) [nats] of the (mean) trajectory (`TrajectoryGaussian.log_prob`);
  for ours also the average over the 1000 samples. For reference the demo mean scores 66.0 and
  the 7 demos 63.2 on average.
* jerk: mean squared third difference along time [mm^2 / step^6] of the (mean) trajectory;
  for ours also over the 1000 samples. For reference: demo mean 0.061, the demos 0.21.
* variance kept (ours only): mean over DoFs and steps of var_q(t) / var_d(t), over all steps
  and over the steps more than 6 steps away from every step whose demo mean is within the
  safety radius of the obstacle (the 2 x 3 reference set of benchmarks/letters.md).
* time: seconds of the optimisation call; for ours, the optimisation loop (the call minus
  its chain merge) plus the merge of the row (blend: 0.1-0.3 s per window overlap).

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/compare_stomp.py`` from the repo root
(~1.5 minutes, most of it the blend merges). Writes benchmarks/compare_stomp.md and
benchmarks/compare_stomp.json.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch
from evaluate_letters import machine_info, source_fingerprint

from torch_demoopt.baselines import StompConfig, stomp, trajectory_metrics
from torch_demoopt.costs import ObstacleReward, collision_free
from torch_demoopt.demos import load_lasa
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.metrics import mean_squared_jerk
from torch_demoopt.optim.merge import merge_windows
from torch_demoopt.optim.optimize import MergeConfig, OptimizerConfig, WindowConfig, optimize
from torch_demoopt.optim.windows import Windows
from torch_demoopt.scene import Circle, Scene

HERE = Path(__file__).resolve().parent
SHAPE, T_POINTS, OBSTACLE_STEP = "heee", 41, 15
OBSTACLE_RADIUS, SAFETY_RADIUS, OBSTACLE_WEIGHT = 3.0, 1.0, 100.0
SEEDS = tuple(range(10))
N_SAMPLES = 1000
MERGE_KINDS = ("chain", "average", "blend")
REFERENCE_GAP = 6  # "far" = more than 2 x 3 steps from the near steps

STOMP_VARIANTS = {
    "STOMP correlated": StompConfig(),
    "STOMP uncorrelated": StompConfig(noise="uncorrelated"),
    "STOMP correlated, w=0": StompConfig(smoothness_weight=0.0),
    "STOMP uncorrelated, w=0": StompConfig(noise="uncorrelated", smoothness_weight=0.0),
    "STOMP uncorrelated + M": StompConfig(noise="uncorrelated", smooth_update=True),
    # the closest-to-the-demos STOMP of a small hand sweep (noise 0.25-1, decay, w 0-1)
    "STOMP correlated, w=0, noise 0.25": StompConfig(smoothness_weight=0.0, noise_std=0.25),
    "STOMP uncorrelated, noise 0.3": StompConfig(noise="uncorrelated", noise_std=0.3),
}


def jerk(x: torch.Tensor) -> float:
    """(N, T, D) -> mean squared third difference (`metrics.mean_squared_jerk`) as a float."""
    return float(mean_squared_jerk(x))


def build_scene() -> dict:
    positions = load_lasa(SHAPE, T_POINTS).positions  # (7, 41, 2) [mm]
    demos = fit_trajectory_gaussian(positions)
    center = demos.mean[OBSTACLE_STEP]
    scene = Scene([Circle(tuple(center.tolist()), OBSTACLE_RADIUS)], 2, SAFETY_RADIUS)
    sdf = scene.analytic_sdf
    reward = ObstacleReward(sdf, SAFETY_RADIUS, OBSTACLE_WEIGHT)
    near = sdf(demos.mean) <= SAFETY_RADIUS  # (T,)
    t = torch.arange(T_POINTS)
    gap = (t[:, None] - t[near][None, :]).abs().amin(-1)
    return {
        "positions": positions,
        "demos": demos,
        "center": center,
        "sdf": sdf,
        "reward": reward,
        "far": gap > REFERENCE_GAP,
    }


def merged_metrics(
    q, demos, sdf, far: torch.Tensor, seed: int, unit: float = 1.0, extra=None
) -> dict:
    """Metrics of one merged distribution q (mean (T, D), covariance (T*D, T*D)).

    far: (T,) bool steps of "variance kept (far)"; seed: the metric samples use generator
    1000 + seed; unit: factor from trajectory units to reported length units (deviation x
    unit, jerk x unit^2; log-likelihoods stay in the trajectory units); extra: optional
    (N, T, D) trajectories -> dict of floats, added for the samples and, prefixed "mean_",
    for the mean trajectory.
    """
    m = trajectory_metrics(q.mean, demos, sdf)
    with torch.no_grad():
        x = q.sample(N_SAMPLES, torch.Generator().manual_seed(1000 + seed))  # (n, T, D)
        ratio = q.variance / demos.variance  # (T, D)
        more = {}
        if extra is not None:
            more = {**extra(x), **{f"mean_{k}": v for k, v in extra(q.mean[None]).items()}}
        return {
            **more,
            "collision_free": float(collision_free(x, sdf).double().mean()),
            "mean_collision_free": m["collision_free"],
            "max_deviation": m["max_deviation"] * unit,
            "demo_log_likelihood": m["demo_log_likelihood"],
            "samples_demo_log_likelihood": float(demos.log_prob(x).mean()),
            "jerk": m["jerk"] * unit**2,
            "samples_jerk": jerk(x) * unit**2,
            "variance_kept_all": float(ratio.mean()),
            "variance_kept_far": float(ratio[far].mean()) if bool(far.any()) else None,
        }


def run_ours_merges(
    demos,
    reward,
    sdf,
    far: torch.Tensor,
    seed: int,
    optimizer: OptimizerConfig | None = None,
    window: WindowConfig | None = None,
    merge: MergeConfig | None = None,
    unit: float = 1.0,
    extra=None,
) -> dict[str, dict]:
    """One `optimize` run (generator `seed`), its final windows merged by every kind.

    Returns kind -> `merged_metrics` plus seconds (optimisation loop + that merge),
    iterations, status and merge_repaired (`extra`: see `merged_metrics`). The blend merge
    continues the optimiser's generator, so each kind's distribution is exactly what
    `optimize` with that merge.kind returns (chain and average draw nothing).
    """
    optimizer = optimizer or OptimizerConfig()
    window = window or WindowConfig()
    merge = merge or MergeConfig()
    g = torch.Generator().manual_seed(seed)
    res = optimize(demos, reward, optimizer, window, replace(merge, kind="chain"), g)
    layout = Windows.build(demos.T, window.size, window.stride)
    merged = {}
    for kind in ("blend", "chain", "average"):  # blend first: it continues g
        t0 = time.perf_counter()
        q, info = merge_windows(
            kind,
            res.windows.flat_mean,
            res.windows.covariance,
            layout,
            demos.D,
            g,
            merge.samples,
            merge.mismatch,
        )
        merged[kind] = (q, info, time.perf_counter() - t0)
    loop_seconds = max(res.seconds - merged["chain"][2], 0.0)
    out = {}
    for kind in MERGE_KINDS:
        q, info, seconds = merged[kind]
        out[kind] = {
            **merged_metrics(q, demos, sdf, far, seed, unit, extra),
            "seconds": loop_seconds + seconds,
            "iterations": res.iterations,
            "status": res.status,
            "merge_repaired": float(info.repaired),
        }
    return out


def run_stomp(sc: dict, config: StompConfig, seed: int, unit: float = 1.0, extra=None) -> dict:
    """STOMP on sc["demos"] / sc["reward"] (generator `seed`); metrics against sc["sdf"],
    deviation x unit and jerk x unit^2; `extra((1, T, D) trajectory) -> dict` added."""
    res = stomp(sc["demos"], sc["reward"], config, torch.Generator().manual_seed(seed))
    m = res.metrics(sc["demos"], sc["sdf"])
    if extra is not None:
        m.update(extra(res.trajectory[None].detach()))
    m["max_deviation"] *= unit
    m["jerk"] *= unit**2
    m["final_cost"] = float(res.history["cost/total"][-1])
    return m


def summarise(runs: list[dict]) -> dict:
    out = {}
    for key in runs[0]:
        vals = [r[key] for r in runs]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            out[key] = {
                "mean": statistics.fmean(vals),
                "std": statistics.stdev(vals) if len(vals) > 1 else 0.0,
                "min": min(vals),
                "max": max(vals),
            }
    return out


def fmt(stat: dict | None, digits: int = 3) -> str:
    if stat is None:
        return "—"
    m, s = stat["mean"], stat["std"]

    def one(v):
        if v != 0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
            return f"{v:.{digits}g}"
        return f"{v:.{digits}f}" if abs(v) < 100 else f"{v:.1f}"

    return f"{one(m)} ± {one(s)}"


COLUMNS = [
    ("collision_free", "collision-free"),
    ("max_deviation", "max dev [mm]"),
    ("demo_log_likelihood", "demo log-lik [nats]"),
    ("jerk", "jerk [mm²/step⁶]"),
    ("variance_kept_all", "var kept (all)"),
    ("variance_kept_far", "var kept (far)"),
    ("seconds", "time [s]"),
]


def table(summary: dict[str, dict], columns=COLUMNS) -> str:
    head = "| method | " + " | ".join(h for _, h in columns) + " |"
    sep = "|---|" + "|".join("---" for _ in columns) + "|"
    rows = []
    for name, s in summary.items():
        rows.append(f"| {name} | " + " | ".join(fmt(s.get(k)) for k, _ in columns) + " |")
    return "\n".join([head, sep, *rows])


def claims(
    summary: dict[str, dict],
    ours: str = "ours (mean trajectory)",
    samples: str = "ours (1000 samples)",
    variants=None,
    unit: str = "mm",
) -> tuple[list[str], dict]:
    """The thesis' two claims for one of our rows against every STOMP row, from the numbers.

    Returns one line per STOMP variant and {"closer", "smoother", "smoother_samples",
    "uncorrelated", "both_hold", "variants"}: the variants ours' mean trajectory is closer
    to (smaller max deviation *and* higher demo log-likelihood) and smoother than (jerk),
    those ours' samples are smoother than, the uncorrelated variants without the
    projection M, and whether both claims (mean trajectory) hold against all of those.
    """
    variants = list(variants if variants is not None else STOMP_VARIANTS)
    o, smp = summary[ours], summary[samples]
    lines, closer_to, smoother_than, smoother_samples = [], [], [], []
    for name in variants:
        st = summary[name]
        closer = (
            o["max_deviation"]["mean"] < st["max_deviation"]["mean"]
            and o["demo_log_likelihood"]["mean"] > st["demo_log_likelihood"]["mean"]
        )
        smoother = o["jerk"]["mean"] < st["jerk"]["mean"]
        (closer_to if closer else []).append(name)
        (smoother_than if smoother else []).append(name)
        (smoother_samples if smp["jerk"]["mean"] < st["jerk"]["mean"] else []).append(name)
        lines.append(
            f"- vs {name} (collision-free {st['collision_free']['mean']:.2f}): ours closer to "
            f"the demos (smaller max deviation *and* higher demo log-likelihood of the mean "
            f"trajectory): {'yes' if closer else 'no'} "
            f"({o['max_deviation']['mean']:.2f} vs {st['max_deviation']['mean']:.2f} {unit}, "
            f"{o['demo_log_likelihood']['mean']:.4g} vs "
            f"{st['demo_log_likelihood']['mean']:.4g} nats); smoother (jerk): mean trajectory "
            f"{'yes' if smoother else 'no'} "
            f"({o['jerk']['mean']:.3g} vs {st['jerk']['mean']:.3g}), samples "
            f"{'yes' if smp['jerk']['mean'] < st['jerk']['mean'] else 'no'} "
            f"({smp['jerk']['mean']:.3g})."
        )
    unc = [n for n in variants if "uncorrelated" in n and "+ M" not in n]
    both = all(n in closer_to and n in smoother_than for n in unc)
    return lines, {
        "closer": closer_to,
        "smoother": smoother_than,
        "smoother_samples": smoother_samples,
        "uncorrelated": unc,
        "both_hold": both,
        "variants": variants,
    }


def verdict(summary: dict[str, dict]) -> list[str]:
    """Plain statements on the thesis' two claims, from the numbers (chain merge in detail,
    one summary line per other merge)."""
    lines, c = claims(summary)
    n = len(c["variants"])
    lines += [
        "",
        f"Summary: ours is closer to the demos than {len(c['closer'])} of {n} "
        f"STOMP variants ({'; '.join(c['closer']) or 'none'}); not closer than "
        f"{'; '.join(v for v in c['variants'] if v not in c['closer']) or 'none'}. "
        f"Ours' mean trajectory is smoother than "
        f"{'; '.join(c['smoother']) or 'none'}. Against STOMP with uncorrelated noise "
        f"(no smoothing projection: {'; '.join(c['uncorrelated'])}) both claims "
        f"{'hold' if c['both_hold'] else 'do NOT all hold'}.",
    ]
    for kind in MERGE_KINDS[1:]:
        _, ck = claims(summary, *row_names(kind))
        lines += [
            "",
            f"With the {kind} merge: closer to the demos than {len(ck['closer'])} of {n} "
            f"({'; '.join(ck['closer']) or 'none'}); smoother than "
            f"{'; '.join(ck['smoother']) or 'none'}; against uncorrelated STOMP both claims "
            f"{'hold' if ck['both_hold'] else 'do NOT all hold'}.",
        ]
    return lines


def row_names(kind: str) -> tuple[str, str]:
    """Table rows of one merge kind: (mean trajectory, 1000 samples); chain keeps the
    historical names "ours (...)"."""
    tag = "ours" if kind == "chain" else f"ours, {kind} merge"
    return f"{tag} (mean trajectory)", f"{tag} ({N_SAMPLES} samples)"


def ours_rows(runs: list[dict]) -> tuple[dict, dict]:
    """Per-seed metrics of one merge kind -> (mean-trajectory row, samples row) summaries."""
    s = summarise(runs)
    mean_row = {
        k: s[k]
        for k in (
            "max_deviation",
            "demo_log_likelihood",
            "jerk",
            "variance_kept_all",
            "variance_kept_far",
            "seconds",
        )
        if k in s
    }
    mean_row["collision_free"] = s["mean_collision_free"]
    sample_row = {
        "collision_free": s["collision_free"],
        "demo_log_likelihood": s["samples_demo_log_likelihood"],
        "jerk": s["samples_jerk"],
        **{k: s[k] for k in ("variance_kept_all", "variance_kept_far", "seconds") if k in s},
    }
    return mean_row, sample_row


def main() -> None:
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    sc = build_scene()
    demos = sc["demos"]
    keys = {kind: "ours" if kind == "chain" else f"ours, {kind} merge" for kind in MERGE_KINDS}
    runs: dict[str, list[dict]] = {keys[k]: [] for k in MERGE_KINDS}
    for seed in SEEDS:
        per_kind = run_ours_merges(sc["demos"], sc["reward"], sc["sdf"], sc["far"], seed)
        for kind in MERGE_KINDS:
            runs[keys[kind]].append(per_kind[kind])
        print(
            f"ours seed {seed}: "
            + ", ".join(f"{k} {per_kind[k]['collision_free']:.3f}" for k in MERGE_KINDS)
            + f" collision-free, {per_kind['chain']['seconds']:.2f} s",
            flush=True,
        )
    for name, cfg in STOMP_VARIANTS.items():
        runs[name] = [run_stomp(sc, cfg, seed) for seed in SEEDS]
        print(f"{name}: done", flush=True)

    summary = {}
    for kind in MERGE_KINDS:
        mean_name, sample_name = row_names(kind)
        summary[mean_name], summary[sample_name] = ours_rows(runs[keys[kind]])
    for name in STOMP_VARIANTS:
        summary[name] = summarise(runs[name])

    ref_mean = trajectory_metrics(demos.mean, demos, sc["sdf"])
    refs = {
        "demo mean": ref_mean,
        "demos (average over the 7)": {
            "demo_log_likelihood": float(demos.log_prob(sc["positions"]).mean()),
            "jerk": jerk(sc["positions"]),
            "max_deviation": float((sc["positions"] - demos.mean).norm(dim=-1).amax(-1).mean()),
        },
    }

    tbl = table(summary)
    lines = verdict(summary)
    elapsed = time.perf_counter() - t_start
    md = [
        "# Ours vs STOMP (benchmarks/compare_stomp.py)",
        "",
        f"LASA {SHAPE}, T = {T_POINTS}, circle r = {OBSTACLE_RADIUS:g} mm on the demo mean at "
        f"t = {OBSTACLE_STEP} ({sc['center'][0]:.2f}, {sc['center'][1]:.2f}), safety radius "
        f"{SAFETY_RADIUS:g} mm, ObstacleReward weight {OBSTACLE_WEIGHT:g}, analytic SDF. "
        f"{len(SEEDS)} seeds; mean ± std over seeds. Ours: `optimize()` defaults, the rows "
        "'ours (...)' with the default chain merge, the 'average merge' / 'blend merge' rows "
        "the same optimisation's final windows merged by eq. 3.25 / the seed's "
        "sample-and-blend; "
        "collision-free of the mean row = 0/1 per seed, of the samples row = fraction of "
        f"{N_SAMPLES} samples. STOMP: `StompConfig()` defaults unless named; collision-free = "
        "0/1 per run. 'w=0': no control cost; '+ M': uncorrelated noise but the update "
        "smoothed by STOMP's M. var kept (far): steps more than 6 steps from the steps "
        "whose demo mean is within the safety radius.",
        "",
        tbl,
        "",
        "References: demo mean — log-lik {:.1f} nats, jerk {:.3f}, collides (it is the "
        "obstacle's centre at t = 15); the 7 demos — log-lik {:.1f} nats, jerk {:.3f}, "
        "max deviation from the mean {:.2f} mm.".format(
            ref_mean["demo_log_likelihood"],
            ref_mean["jerk"],
            refs["demos (average over the 7)"]["demo_log_likelihood"],
            refs["demos (average over the 7)"]["jerk"],
            refs["demos (average over the 7)"]["max_deviation"],
        ),
        "",
        "## Reading the table",
        "",
        "- STOMP returns one trajectory; ours a distribution. Deviation, log-likelihood and "
        "jerk of ours are given for its mean trajectory (comparable with STOMP's single "
        "trajectory) and, where defined, for its samples.",
        "- STOMP's control cost 1/2 theta^T R theta pulls towards the minimum-acceleration "
        "trajectory, i.e. it straightens the letter; because the rollout costs are normalised "
        "by (max - min) before exponentiation, even a small control cost keeps driving "
        "full-size updates once the obstacle is cleared. The 'w=0' rows remove it.",
        "- With uncorrelated noise and no smoothing projection the update is a weighted mean "
        "of white noise, so every iteration adds roughness; '+ M' smooths it with STOMP's "
        "projection but then clears the obstacle in only some seeds within 100 iterations.",
        "- The merges share one optimisation per seed. The coupled loop's final windows are "
        "marginals of one Gaussian, so chain and average give the same mean trajectory (to "
        "rounding) and differ only in the covariance beyond a window (chain: Gauss-Markov; "
        "average: zero outside the band, repaired); blend re-fits a Gaussian to sample chains "
        "blended over the overlaps, which smooths its samples and keeps a little less variance, "
        "at ~0.2-0.3 s per window overlap.",
        "",
        "## The thesis' claims, checked",
        "",
        *lines,
        "",
        f"Total runtime {elapsed:.0f} s on {platform.processor() or 'this CPU'} "
        f"({torch.get_num_threads()} torch thread).",
        "",
    ]
    (HERE / "compare_stomp.md").write_text("\n".join(md))
    out = {
        "scene": {
            "shape": SHAPE,
            "T": T_POINTS,
            "obstacle_step": OBSTACLE_STEP,
            "center": sc["center"].tolist(),
            "radius": OBSTACLE_RADIUS,
            "safety_radius": SAFETY_RADIUS,
            "weight": OBSTACLE_WEIGHT,
            "sdf": "analytic",
        },
        "seeds": list(SEEDS),
        "configs": {
            "ours": {
                "optimizer": asdict(OptimizerConfig()),
                "window": asdict(WindowConfig()),
                "merge": asdict(MergeConfig()),
            },
            **{k: asdict(v) for k, v in STOMP_VARIANTS.items()},
        },
        "summary": summary,
        "references": refs,
        "runs": runs,
        "verdict": lines,
        "seconds_total": elapsed,
        "machine": machine_info(),
        "source": source_fingerprint(),
    }
    (HERE / "compare_stomp.json").write_text(
        json.dumps(out, indent=1, allow_nan=False, default=_json_default)
    )
    print()
    print(tbl)
    print()
    print("\n".join(lines))
    print(f"\nwrote {HERE / 'compare_stomp.md'} and .json in {elapsed:.0f} s")


def _json_default(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    raise TypeError(f"not JSON serialisable: {v!r}")


if __name__ == "__main__":
    main()
