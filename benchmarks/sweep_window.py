"""Window-size sweep on LASA heee (seed Figs. 3.11 / 3.16): smaller windows keep more
variance far from the obstacle.

Standard letter scene (see `evaluate_letters.py`), B = 1, every other parameter the
optimiser's default; window sizes 3, 5, 11, 21, 41 (41 = one window over the whole
movement). Per size: collision-free rate, KL(final || d), and the variance ratio
sigma^2_final / sigma^2_d far from the obstacle.

"Far" as metrics.json defines it is relative to the run's own window length S (more than
2 S steps from every step where the demo mean is within the safety radius). With T = 41
and the obstacle at t = 15, no step is more than 42 steps away, so for S = 21 and 41 that
metric is None by definition, and for S = 11 it rests on a step or two. To compare the
sizes on *the same* time steps the sweep also reports the ratio over a fixed reference
set (more than 2 x 3 = 6 steps from the near steps, the far set of the smallest window),
and over all steps; the plot shows all three.

Run: ``.venv/bin/python benchmarks/sweep_window.py`` (from the repo root). Writes
benchmarks/window_sweep.md, benchmarks/window_sweep.json, benchmarks/window_sweep.png.
"""

from __future__ import annotations

import json
import time
import traceback

import torch
from evaluate_letters import (  # noqa: E402  (sibling script, shared scene + metrics)
    HERE,
    REFERENCE_S,
    SEED,
    evaluate,
    letter_scene,
    machine_info,
    markdown_table,
    source_fingerprint,
)

from torch_demoopt.metrics import far_steps
from torch_demoopt.optim.optimize import (
    MergeConfig,
    OptimizerConfig,
    WindowConfig,
    optimize,
)

SIZES = (3, 5, 11, 21, 41)
SHAPE = "heee"


def main() -> None:
    torch.set_num_threads(1)
    sc = letter_scene(SHAPE)
    demos = sc["demos"]
    near = sc["sdf"](demos.mean) <= sc["reward"].safety_radius  # (T,)
    rows = []
    per_step = {}
    for size in SIZES:
        window = WindowConfig(size=str(size))
        gen = torch.Generator().manual_seed(SEED)
        try:
            res = optimize(demos, sc["reward"], OptimizerConfig(B=1.0), window, MergeConfig(), gen)
        except Exception as e:
            print(f"window {size}: CRASH {type(e).__name__}: {e}", flush=True)
            traceback.print_exc()
            rows.append(
                {
                    "window": size,
                    "error": f"{type(e).__name__}: {e}",
                    "traceback": traceback.format_exc(),
                }
            )
            continue
        m = evaluate(res.final, demos, sc["sdf"], size, torch.Generator().manual_seed(SEED + 1))
        rows.append(
            {
                "window": size,
                **m,
                "iterations": res.iterations,
                "status": res.status,
                "seconds": res.seconds,
                "merge_repaired": res.merge.repaired,
            }
        )
        per_step[size] = (res.final.variance / demos.variance).mean(-1).tolist()  # (T,)
        print(
            f"window {size}: collision-free {m['collision_free_rate']:.3f}, KL "
            f"{m['kl_to_demos']:.1f}, var ratio far {m['variance_ratio_far']}, "
            f"(2x{REFERENCE_S} ref) {m['var_ratio_far_S3']:.3f}, {res.seconds:.2f} s",
            flush=True,
        )

    ok = [r for r in rows if "error" not in r]
    ref = [r["var_ratio_far_S3"] for r in ok]
    monotone = all(a >= b for a, b in zip(ref, ref[1:], strict=False))
    cols = [
        ("window", "window S"),
        ("collision_free_rate", "collision-free"),
        ("safety_free_rate", "safety-free"),
        ("kl_to_demos", "KL to demos [nats]"),
        ("variance_ratio_far", "var ratio far (>2S)"),
        ("far_steps", "far steps (>2S)"),
        ("var_ratio_far_S3", f"var ratio far (>2x{REFERENCE_S} ref)"),
        ("var_ratio_all", "var ratio (all steps)"),
        ("jerk_ratio", "jerk ratio"),
        ("iterations", "it"),
        ("seconds", "time [s]"),
    ]
    ref_far = far_steps(near, REFERENCE_S)
    text = (
        "\n".join(
            [
                "# Window-size sweep on LASA heee (benchmarks/sweep_window.py)",
                "",
                "Standard letter scene, B = 1, default config otherwise. 'far (>2S)' is the "
                "metrics.json definition (relative to each run's window; None when no step is far "
                "enough); the reference column uses the same "
                f"{int(ref_far.sum())} steps for every size (more than {2 * REFERENCE_S} steps "
                f"from the {int(near.sum())} steps where the demo mean is within the safety "
                "radius).",
                "",
                markdown_table(rows, cols),
                "",
                f"Reference-set variance ratio non-increasing with window size: {monotone}.",
                "",
                f"Library source: {source_fingerprint()}.",
            ]
        )
        + "\n"
    )
    (HERE / "window_sweep.md").write_text(text)
    (HERE / "window_sweep.json").write_text(
        json.dumps(
            {
                "machine": machine_info(),
                "source": source_fingerprint(),
                "shape": SHAPE,
                "near_steps": torch.nonzero(near).reshape(-1).tolist(),
                "reference_far_steps": torch.nonzero(ref_far).reshape(-1).tolist(),
                "rows": rows,
                "per_step_variance_ratio": per_step,
                "reference_ratio_non_increasing": monotone,
            },
            indent=2,
        )
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.5, 4.2), constrained_layout=True)
    s = [r["window"] for r in ok]
    ax.plot(
        s,
        [r["var_ratio_far_S3"] for r in ok],
        "o-",
        label=f"far: > 2x{REFERENCE_S} steps from obstacle (same steps for all S)",
    )
    own = [
        (r["window"], r["variance_ratio_far"]) for r in ok if r["variance_ratio_far"] is not None
    ]
    if own:
        ax.plot(
            *zip(*own, strict=True), "s--", label="far: > 2S steps (metrics.json; None for large S)"
        )
    ax.plot(s, [r["var_ratio_all"] for r in ok], "^:", label="all steps")
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks(s, [str(v) for v in s])
    ax.set_xlabel("window size S [steps]")
    ax.set_ylabel("mean sigma^2_final / sigma^2_demo")
    ax.set_title(f"LASA {SHAPE}: variance kept vs window size")
    ax.legend(fontsize=8)
    t = torch.arange(demos.T)
    for size, ratio in per_step.items():
        ax2.plot(t, ratio, label=f"S={size}")
    for tt in torch.nonzero(near).reshape(-1).tolist():
        ax2.axvspan(tt - 0.5, tt + 0.5, color="tab:red", alpha=0.15, lw=0)
    ax2.set_xlabel("time step t (red: demo mean within the safety radius)")
    ax2.set_ylabel("sigma^2_final / sigma^2_demo (mean over DoFs)")
    ax2.set_yscale("log")
    ax2.set_title("per time step")
    ax2.legend(fontsize=8)
    fig.savefig(HERE / "window_sweep.png", dpi=110)
    plt.close(fig)
    print()
    print(text)
    print("wrote benchmarks/window_sweep.md, window_sweep.json, window_sweep.png")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.1f} s")
