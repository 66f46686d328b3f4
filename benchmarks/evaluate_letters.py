"""Letter benchmark: the default optimiser on many LASA shapes, merges, and demo recovery.

What this measures (issue 2, "How we will judge it"):

1. **Shapes.** For >= 8 LASA shapes, the *standard letter scene* and the *default* config
   (dataclass defaults, no per-shape tuning): collision-free rate, safety-free rate, KL to
   the demos, variance ratio far from the obstacle, mean max deviation, jerk ratio, time.
2. **Merges** on heee: coupled windows (ours) and independent windows (the seed), each
   final window set merged by chain / average / blend with `merge_windows`.
3. **Recovery** on heee without obstacles: KL(initial || d) and KL(final || d), and a
   figure of the correlation matrices of d, the initial and the final distribution. The
   default window (11) is compared with one window over the whole movement (41), because
   correlations between steps further apart than a window cannot be learnt by windows.

Standard letter scene: LASA shape resampled to T = 41 points, one circle of radius 3 [mm]
centred on the demo mean at t = 15, safety radius 1.0 [mm], ObstacleReward weight 100,
the distance field a `GridSDF.from_primitives` over the demos' bounds + 10 mm at 256^2.

The metric definitions are those of metrics.json (issue 2, item 10), computed here
locally so the benchmark does not depend on the library's metrics module:

- collision_free_rate: fraction of 1000 samples of the final distribution whose every
  point has SDF > 0; safety_free_rate: the same with SDF > safety radius.
- kl_to_demos: KL(final || d) over the whole trajectory [nats].
- variance_ratio_far: mean over DoFs and time steps of sigma^2_final / sigma^2_d over the
  steps more than two window lengths (2 S) away from every step t with
  sdf(mu_d(t)) <= safety radius; all steps when there is no such step; None when no
  step is that far.
- jerk_ratio: mean squared third difference of 1000 samples of the final distribution
  over the same for 1000 samples of d.
- mean_max_deviation: max_t ||mu_final(t) - mu_d(t)|| [mm].

With S = 11 and an obstacle at t = 15 of 41, "more than 22 steps from the obstacle" leaves
at most the last step or two, so ``variance_ratio_far`` is None or rests on very few
steps. The tables therefore also give ``var_ratio_far_S3``: the same ratio over the steps
more than 2 x 3 = 6 steps away from the near steps (a fixed reference set, independent of
the window size), and ``var_ratio_all``: over all steps.

Run: ``.venv/bin/python benchmarks/evaluate_letters.py`` (from the repo root). Writes
benchmarks/letters.md, benchmarks/letters.json, benchmarks/recovery.png.
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
import traceback
from dataclasses import asdict
from pathlib import Path

import torch

from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.demos import load_lasa
from torch_demoopt.distributions.fit import Regularization, fit_trajectory_gaussian
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.metrics import far_steps, mean_squared_jerk
from torch_demoopt.optim.merge import merge_windows
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizerConfig,
    WindowConfig,
    optimize,
)
from torch_demoopt.optim.windows import Windows
from torch_demoopt.scene import GridSDF, Sphere

HERE = Path(__file__).resolve().parent
SHAPES = (
    "heee",
    "Angle",
    "CShape",
    "GShape",
    "JShape",
    "Leaf_1",
    "Sshape",
    "Worm",
    "Snake",
    "Trapezoid",
)
T_POINTS = 41
OBSTACLE_STEP = 15
OBSTACLE_RADIUS = 3.0
SAFETY_RADIUS = 1.0
OBSTACLE_WEIGHT = 100.0
GRID_MARGIN = 10.0
GRID_RESOLUTION = 256
N_METRIC_SAMPLES = 1000
REFERENCE_S = 3  # fixed window length for the window-independent "far" set
SEED = 0


# ---------------------------------------------------------------------- scene
def letter_scene(shape: str, points: int = T_POINTS, dtype: torch.dtype = torch.float64) -> dict:
    """The standard letter scene for one LASA shape.

    Returns a dict: positions (K, T, 2) [mm], demos (TrajectoryGaussian d), center (2,) [mm],
    obstacle (Sphere), sdf (GridSDF), reward (ObstacleReward).
    """
    positions = load_lasa(shape, points, dtype=dtype).positions  # (K, T, 2)
    demos = fit_trajectory_gaussian(positions, Regularization())
    center = demos.mean[OBSTACLE_STEP]
    obstacle = Sphere(tuple(center.tolist()), OBSTACLE_RADIUS)
    flat = positions.reshape(-1, positions.shape[-1])
    lower = torch.minimum(flat.amin(0), center - OBSTACLE_RADIUS) - GRID_MARGIN
    upper = torch.maximum(flat.amax(0), center + OBSTACLE_RADIUS) + GRID_MARGIN
    sdf = GridSDF.from_primitives([obstacle], lower, upper, GRID_RESOLUTION, dtype=dtype)
    reward = ObstacleReward(sdf, SAFETY_RADIUS, OBSTACLE_WEIGHT)
    return {
        "positions": positions,
        "demos": demos,
        "center": center,
        "obstacle": obstacle,
        "sdf": sdf,
        "reward": reward,
    }


def zero_reward(x: torch.Tensor) -> torch.Tensor:
    """No obstacles: (N, T, D) -> (N, T) zeros."""
    return x.new_zeros(x.shape[:-1])


# -------------------------------------------------------------------- metrics


def _ratio_over(final: TrajectoryGaussian, demos: TrajectoryGaussian, mask: torch.Tensor):
    if not bool(mask.any()):
        return None
    return float((final.variance / demos.variance)[mask].mean())


def evaluate(
    final: TrajectoryGaussian,
    demos: TrajectoryGaussian,
    sdf,
    window_size: int,
    generator: torch.Generator,
    safety_radius: float = SAFETY_RADIUS,
) -> dict:
    """The metrics of the module docstring for one final distribution."""
    with torch.no_grad():
        x = final.sample(N_METRIC_SAMPLES, generator)  # (n, T, D)
        d = sdf(x)  # (n, T)
        near = sdf(demos.mean) <= safety_radius  # (T,)
        far = far_steps(near, window_size)
        y = demos.sample(N_METRIC_SAMPLES, generator)
        return {
            "collision_free_rate": float((d > 0).all(-1).double().mean()),
            "safety_free_rate": float((d > safety_radius).all(-1).double().mean()),
            "kl_to_demos": float(final.kl(demos)),
            "variance_ratio_far": _ratio_over(final, demos, far),
            "far_steps": int(far.sum()),
            "var_ratio_far_S3": _ratio_over(final, demos, far_steps(near, REFERENCE_S)),
            "var_ratio_all": _ratio_over(final, demos, torch.ones_like(far)),
            "mean_max_deviation": float((final.mean - demos.mean).norm(dim=-1).amax()),
            "jerk_ratio": float(mean_squared_jerk(x) / mean_squared_jerk(y)),
        }


def window_length(window: WindowConfig, T: int) -> int:  # noqa: N803
    return Windows.build(T, window.size, window.stride).size


# --------------------------------------------------------------------- output
def fmt(v, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if v != 0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
            return f"{v:.{digits}g}"
        return f"{v:.{digits}f}"
    return str(v)


def markdown_table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    """rows of dicts -> markdown table; columns are (key, header)."""
    head = "| " + " | ".join(h for _, h in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(fmt(r.get(k)) for k, _ in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def machine_info() -> dict:
    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {
        "python": sys.version.split()[0],
        "torch": torch.__version__,
        "platform": platform.platform(),
        "cpu": model,
        "cpu_count": __import__("os").cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }
    try:
        info["loadavg_1_5_15"] = list(__import__("os").getloadavg())
    except OSError:
        pass
    return info


def source_fingerprint() -> dict:
    """Which library code produced the numbers: git HEAD, dirty files, hash of the sources."""
    import hashlib
    import subprocess

    root = HERE.parent
    digest = hashlib.sha256()
    newest = 0.0
    for f in sorted((root / "torch_demoopt").rglob("*.py")):
        digest.update(f.relative_to(root).as_posix().encode())
        digest.update(f.read_bytes())
        newest = max(newest, f.stat().st_mtime)
    out = {
        "sources_sha256": digest.hexdigest()[:16],
        "newest_source_mtime": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(newest)),
        "run_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    try:
        out["git_head"] = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--", "torch_demoopt"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        out["dirty_library_files"] = [line[3:] for line in status.splitlines()]
    except (OSError, subprocess.CalledProcessError):
        pass
    return out


def _log(msg: str) -> None:
    print(msg, flush=True)


# ----------------------------------------------------------------------- runs
def run_shapes(shapes=SHAPES) -> list[dict]:
    rows = []
    config, window, merge = OptimizerConfig(), WindowConfig(), MergeConfig()
    for i, shape in enumerate(shapes):
        sc = letter_scene(shape)
        gen = torch.Generator().manual_seed(SEED)
        t0 = time.perf_counter()
        try:
            res = optimize(sc["demos"], sc["reward"], config, window, merge, gen)
        except Exception as e:  # report, never hide: the lead wants the traceback
            _log(f"[{i + 1}/{len(shapes)}] {shape}: CRASH {type(e).__name__}: {e}")
            traceback.print_exc()
            rows.append(
                {
                    "shape": shape,
                    "error": f"{type(e).__name__}: {e}",
                    "traceback": traceback.format_exc(),
                }
            )
            continue
        wall = time.perf_counter() - t0
        m = evaluate(
            res.final,
            sc["demos"],
            sc["sdf"],
            window_length(window, sc["demos"].T),
            torch.Generator().manual_seed(SEED + 1),
        )
        row = {
            "shape": shape,
            "obstacle": (
                f"circle r={OBSTACLE_RADIUS:g} @ ({sc['center'][0]:.1f}, {sc['center'][1]:.1f})"
            ),
            **m,
            "seconds": res.seconds,
            "wall_seconds": wall,
            "iterations": res.iterations,
            "status": res.status,
            "merge_repaired": res.merge.repaired,
        }
        rows.append(row)
        _log(
            f"[{i + 1}/{len(shapes)}] {shape}: collision-free {m['collision_free_rate']:.3f}, "
            f"KL {m['kl_to_demos']:.2f}, {res.iterations} it, {res.seconds:.2f} s"
        )
    return rows


def run_merges(shape: str = "heee") -> list[dict]:
    sc = letter_scene(shape)
    demos = sc["demos"]
    rows = []
    for coupled in (True, False):
        window = WindowConfig(coupled=coupled)
        label = "coupled (ours)" if coupled else "independent (seed)"
        gen = torch.Generator().manual_seed(SEED)
        try:
            res = optimize(demos, sc["reward"], OptimizerConfig(), window, MergeConfig(), gen)
        except Exception as e:
            _log(f"merge comparison, {label}: optimize CRASH {type(e).__name__}: {e}")
            traceback.print_exc()
            rows.append(
                {
                    "windows": label,
                    "merge": "(optimize)",
                    "error": f"{type(e).__name__}: {e}",
                    "traceback": traceback.format_exc(),
                }
            )
            continue
        wins = Windows.build(demos.T, window.size, window.stride)
        for kind in ("chain", "average", "blend"):
            mgen = torch.Generator().manual_seed(SEED + 2)
            t0 = time.perf_counter()
            try:
                final, info = merge_windows(
                    kind, res.windows.flat_mean, res.windows.covariance, wins, demos.D, mgen
                )
            except Exception as e:
                _log(f"merge comparison, {label} + {kind}: CRASH {type(e).__name__}: {e}")
                traceback.print_exc()
                rows.append(
                    {
                        "windows": label,
                        "merge": kind,
                        "error": f"{type(e).__name__}: {e}",
                        "traceback": traceback.format_exc(),
                    }
                )
                continue
            merge_s = time.perf_counter() - t0
            m = evaluate(
                final, demos, sc["sdf"], wins.size, torch.Generator().manual_seed(SEED + 1)
            )
            rows.append(
                {
                    "windows": label,
                    "merge": kind,
                    **m,
                    "merge_seconds": merge_s,
                    "repaired": info.repaired,
                    "kept_fraction": info.kept_fraction,
                    "optimize_seconds": res.seconds,
                    "iterations": res.iterations,
                }
            )
            _log(
                f"merge comparison, {label} + {kind}: collision-free "
                f"{m['collision_free_rate']:.3f}, KL {m['kl_to_demos']:.2f}, "
                f"merge {merge_s * 1e3:.1f} ms"
            )
    return rows


def correlation(cov: torch.Tensor) -> torch.Tensor:
    s = cov.diagonal().sqrt()
    return cov / (s[:, None] * s[None, :])


def run_recovery(shape: str = "heee", figure: Path | None = HERE / "recovery.png") -> list[dict]:
    """No obstacle: default config, plus one window over the whole movement for contrast.

    Returns one row per window size; the first row is the default config.
    """
    sc = letter_scene(shape)
    demos = sc["demos"]
    corr_d = correlation(demos.covariance)
    rows, panels = [], [(corr_d, "demonstrations d")]
    for size, label in ((WindowConfig().size, "default"), (str(demos.T), "single window")):
        window = WindowConfig(size=size)
        gen = torch.Generator().manual_seed(SEED)
        res = optimize(demos, zero_reward, OptimizerConfig(), window, MergeConfig(), gen)
        kl0 = float(res.initial.kl(demos))
        kl1 = float(res.final.kl(demos))
        m = evaluate(
            res.final,
            demos,
            sc["sdf"],
            window_length(window, demos.T),
            torch.Generator().manual_seed(SEED + 1),
        )
        corr_0 = correlation(res.initial.covariance)
        corr_1 = correlation(res.final.covariance)
        rows.append(
            {
                "shape": shape,
                "config": f"{label} (window {size})",
                "kl_to_demos_initial": kl0,
                "kl_to_demos_final": kl1,
                "kl_final_over_initial": kl1 / kl0 if kl0 > 0 else None,
                "kl_min_over_iterations": float(res.history["kl/demos"].min()),
                "corr_mean_abs_error_initial": float((corr_0 - corr_d).abs().mean()),
                "corr_mean_abs_error_final": float((corr_1 - corr_d).abs().mean()),
                "corr_max_abs_error_final": float((corr_1 - corr_d).abs().max()),
                "var_ratio_all": m["var_ratio_all"],
                "jerk_ratio": m["jerk_ratio"],
                "mean_max_deviation": m["mean_max_deviation"],
                "iterations": res.iterations,
                "status": res.status,
                "seconds": res.seconds,
            }
        )
        if label == "default":
            panels.append((corr_0, f"initial (KL to d = {kl0:.3g} nats)"))
        panels.append(
            (corr_1, f"final, window {size}, {res.iterations} it\n(KL to d = {kl1:.3g} nats)")
        )
        _log(f"recovery, window {size}: KL {kl0:.4g} -> {kl1:.4g} nats, {res.iterations} it")
    if figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(
            1, len(panels), figsize=(4.2 * len(panels), 4.6), constrained_layout=True
        )
        for ax, (c, title) in zip(axes, panels, strict=True):
            im = ax.imshow(c.cpu().numpy(), vmin=-1, vmax=1, cmap="RdBu_r")
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("flat index t*D + d")
        axes[0].set_ylabel("flat index t*D + d")
        fig.colorbar(im, ax=list(axes), shrink=0.8, label="correlation")
        fig.suptitle(
            f"LASA {shape}, no obstacle: correlation of d, the uncorrelated start, and "
            f"the optimised distribution (T={demos.T}, D={demos.D}, B=1)"
        )
        fig.savefig(figure, dpi=110)
        plt.close(fig)
    return rows


# ----------------------------------------------------------------------- main
SHAPE_COLUMNS = [
    ("shape", "shape"),
    ("obstacle", "obstacle [mm]"),
    ("collision_free_rate", "collision-free"),
    ("safety_free_rate", "safety-free"),
    ("kl_to_demos", "KL to demos [nats]"),
    ("variance_ratio_far", "var ratio far"),
    ("far_steps", "far steps"),
    ("var_ratio_far_S3", "var ratio far (2x3 ref)"),
    ("mean_max_deviation", "max dev [mm]"),
    ("jerk_ratio", "jerk ratio"),
    ("iterations", "it"),
    ("seconds", "time [s]"),
]
MERGE_COLUMNS = [
    ("windows", "windows"),
    ("merge", "merge"),
    ("collision_free_rate", "collision-free"),
    ("safety_free_rate", "safety-free"),
    ("kl_to_demos", "KL to demos [nats]"),
    ("variance_ratio_far", "var ratio far"),
    ("var_ratio_far_S3", "var ratio far (2x3 ref)"),
    ("repaired", "repaired"),
    ("merge_seconds", "merge time [s]"),
    ("optimize_seconds", "optimize [s]"),
]
RECOVERY_COLUMNS = [
    ("shape", "shape"),
    ("config", "config"),
    ("kl_to_demos_initial", "KL initial [nats]"),
    ("kl_to_demos_final", "KL final [nats]"),
    ("kl_final_over_initial", "final / initial"),
    ("kl_min_over_iterations", "min KL over it"),
    ("corr_mean_abs_error_initial", "mean |corr err| initial"),
    ("corr_mean_abs_error_final", "mean |corr err| final"),
    ("var_ratio_all", "var ratio (all)"),
    ("iterations", "it"),
    ("status", "status"),
    ("seconds", "time [s]"),
]


def main() -> None:
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    _log(f"LASA shapes, standard scene, default config ({len(SHAPES)} shapes)")
    shapes = run_shapes()
    _log("merge comparison on heee")
    merges = run_merges()
    _log("no-obstacle recovery on heee")
    recovery = run_recovery()
    total = time.perf_counter() - t_start

    ok = [r for r in shapes if "error" not in r]
    worst = min((r["collision_free_rate"] for r in ok), default=float("nan"))
    defaults = {
        "optimizer": asdict(OptimizerConfig()),
        "window": asdict(WindowConfig()),
        "merge": asdict(MergeConfig()),
    }
    scene = {
        "T": T_POINTS,
        "obstacle": f"circle radius {OBSTACLE_RADIUS} at demo mean t={OBSTACLE_STEP}",
        "safety_radius": SAFETY_RADIUS,
        "weight": OBSTACLE_WEIGHT,
        "sdf": f"GridSDF.from_primitives, demo bounds + {GRID_MARGIN} mm, {GRID_RESOLUTION}^2",
        "metric_samples": N_METRIC_SAMPLES,
        "seed": SEED,
    }
    errors = [r for r in shapes + merges if "error" in r]

    md = [
        "# Letter benchmark (benchmarks/evaluate_letters.py)",
        "",
        f"Standard scene: LASA shape at T={T_POINTS}, circle r={OBSTACLE_RADIUS:g} mm on the demo "
        f"mean at t={OBSTACLE_STEP}, safety radius {SAFETY_RADIUS:g} mm, weight "
        f"{OBSTACLE_WEIGHT:g}, {GRID_RESOLUTION}^2 GridSDF over demo bounds + {GRID_MARGIN:g} mm. "
        f"Default config {defaults}. Metrics over {N_METRIC_SAMPLES} samples. "
        "'var ratio far' uses far = more than 2 S = 22 steps from the near steps (None when "
        "no step is that far); '(2x3 ref)' uses more than 6 steps.",
        "",
        "## Shapes (default config, no per-shape tuning)",
        "",
        markdown_table(shapes, SHAPE_COLUMNS),
        "",
        f"Lowest collision-free rate: {fmt(worst)} (target >= 0.99 on every shape).",
        "",
        "## Merges on heee (same final windows, merged three ways)",
        "",
        markdown_table(merges, MERGE_COLUMNS),
        "",
        "## No obstacle on heee: recovery of the demo distribution",
        "",
        markdown_table(recovery, RECOVERY_COLUMNS),
        "",
        "Figure: benchmarks/recovery.png (correlation matrices of d, the initial policy, the final "
        "policy with the default window and with a single window).",
        "",
        f"Total benchmark time: {total:.1f} s. Library source: {source_fingerprint()}.",
    ]
    if errors:
        md += ["", "## Errors", ""] + [
            f"- {r.get('shape', r.get('windows'))} {r.get('merge', '')}: {r['error']}"
            for r in errors
        ]
    text = "\n".join(md) + "\n"
    (HERE / "letters.md").write_text(text)
    (HERE / "letters.json").write_text(
        json.dumps(
            {
                "machine": machine_info(),
                "source": source_fingerprint(),
                "scene": scene,
                "defaults": defaults,
                "shapes": shapes,
                "merges": merges,
                "recovery": recovery,
                "total_seconds": total,
            },
            indent=2,
        )
    )
    print()
    print(text)


if __name__ == "__main__":
    main()
