"""ProMP operations on optimised primitives (issue 17): co-activation, a goal switch, a
sequence and a time scaling, against the issue's bars.

- **Co-activation** on LASA heee: the default letter job run twice, its circle (r = 3 mm)
  on the demo mean at phase 0.375 (the default) and at phase 0.7; each optimised
  distribution's ProMP (`promp_from_distribution`), and their product with activations
  (1, 1) (`promp.coactivate`), and their superposition on the demos' ProMP d
  (`promp.superpose`: both changes applied to d). Collision-free rate of 1000 samples
  against each circle and against both (a scene holding the two), the largest distance of
  the mean from d's mean and the jerk ratio against d's samples, for each primitive alone,
  the product and the superposition; seeds 0 and 1. Bar: >= 0.95 where the two detours
  agree.
- **Goal switch**, pick-and-place D, ``promp.blend={from: 2, to: 4, at: 0.5}`` (width 0.2),
  task space and joint space (KUKA iiwa14, whole arm), seeds 0 and 1: metrics.json ``blend``
  (collision-free, end error to box 4, ``max_step_ratio``; joint space: the end effector
  at box 4 and at the grasp). Bars: collision-free >= 0.95, within 1 cm of box 4,
  max_step_ratio <= 1.5.
- **Sequence** of two letters: the optimised heee, then the ProMP of the LASA Angle demos
  (`promp.sequence`): the gap of the mean and of 1000 samples at the junction, in position
  and velocity, over the path's scale (the largest |coordinate| of the mean). Bar: <= 1e-6
  for the mean.
- **Time scaling** by 2 of the optimised heee ProMP: the slow mean at every second step of
  the same time step against the original mean, and its velocities against half the
  original's. Bars: 1e-9.

Single-threaded torch. From the repository root:
``.venv/bin/python benchmarks/promp_operations.py`` (about 4 minutes). Writes
benchmarks/promp_operations.{md,json,png}.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from evaluate_letters import machine_info, markdown_table, source_fingerprint

from torch_demoopt.costs.obstacle import collision_free
from torch_demoopt.metrics import mean_squared_jerk
from torch_demoopt.pipeline import compose, run
from torch_demoopt.promp import coactivate, linear_phase, sequence, superpose
from torch_demoopt.promp.pipeline import promp_from_distribution, trajectory_gaussian
from torch_demoopt.tasks import build_problem

HERE = Path(__file__).resolve().parent
SEEDS = (0, 1)
QUIET = ("logger.figures=false", "logger.tensorboard=false", "logger.progress=false")
PHASES = (0.375, 0.7)  # where the two circles sit on heee's demo mean
# farther apart: detours that do not overlap in time
PLACEMENTS = ((0.2, 0.8), (0.25, 0.75), (0.3, 0.7), PHASES)


def _circle(phase: float) -> str:
    return f"{{kind: circle, center: null, on_demo_mean: {phase}, radius: 3.0}}"


def coactivation(seed: int, phases: tuple[float, float] = PHASES) -> dict:
    """Two heee primitives, each optimised around its own circle, and their products."""
    promps, finals, sdfs = [], [], []
    for phase in phases:
        out = run(
            compose("task=letter", f"seed={seed}", f"scene.obstacles=[{_circle(phase)}]", *QUIET)
        )
        finals.append(out.result.final)
        promps.append(promp_from_distribution(out.result.final))
        sdfs.append(out.problem.sdf)
    demos = promp_from_distribution(out.result.demos)  # d: the same for both runs
    both = build_problem(
        compose(
            "task=letter", "scene.obstacles=[" + ", ".join(_circle(p) for p in phases) + "]", *QUIET
        )
    )
    T = finals[0].T  # noqa: N806
    product = coactivate(promps, [1.0, 1.0])
    superposed = superpose(promps, demos)
    g = torch.Generator().manual_seed(seed + 1)
    d = trajectory_gaussian(demos, T)
    reference_jerk = mean_squared_jerk(d.sample(1000, g))
    row = {"seed": seed, "phases": list(phases)}
    for name, p in (
        ("first", promps[0]),
        ("second", promps[1]),
        ("product", product),
        ("superposed", superposed),
    ):
        q = trajectory_gaussian(p, T)
        x = q.sample(1000, g)
        for k, sdf in enumerate(sdfs, start=1):
            row[f"{name}_free_{k}"] = float(collision_free(x, sdf, 0.0).double().mean())
        row[f"{name}_free"] = float(collision_free(x, both.sdf, 0.0).double().mean())
        row[f"{name}_mean_offset_mm"] = float((q.mean - d.mean).norm(dim=-1).max())
        row[f"{name}_jerk_ratio"] = float(mean_squared_jerk(x) / reference_jerk)
    return row | {
        "_promps": promps,
        "_product": product,
        "_superposed": superposed,
        "_sdf": both.sdf,
        "_T": T,
    }


def goal_switch(seed: int, joint: bool) -> dict:
    overrides = [
        "task=pick_place",
        f"seed={seed}",
        "promp.condition_on=[2,4]",
        "promp.blend={from: 2, to: 4, at: 0.5}",
    ]
    if joint:
        overrides += ["robot=kuka_iiwa14", "space=joint"]
    t0 = time.perf_counter()
    out = run(compose(*overrides, *QUIET))
    b = out.metrics["blend"]
    return {
        "space": "joint (KUKA, whole arm)" if joint else "task",
        "seed": seed,
        "collision_free_rate": b["collision_free_rate"],
        "goal_error_m": b.get("goal_error", b.get("ee_goal_error")),
        "start_error_m": b.get("ee_start_error"),
        "max_step_ratio": b["max_step_ratio"],
        "jerk_ratio": b["jerk_ratio"],
        "box_2_free": out.metrics["conditioned"]["box_2"]["collision_free_rate"],
        "box_4_free": out.metrics["conditioned"]["box_4"]["collision_free_rate"],
        "seconds": time.perf_counter() - t0,
        "_stage": out.stage,
        "_problem": out.problem,
        "_T": (out.joint.joint.demo_dist.T if joint else out.result.final.T),
        "_joint": out.joint,
    }


def _junction(seq, a, b, n: int = 1000) -> dict:
    """Gaps of the sequence at its junction: a's end state against b's start state."""
    D, Ja = seq.n_dofs, a.n_basis  # noqa: N806
    ends = a.basis_matrix(torch.ones(1, dtype=a.dtype), dz_dt=a.phase_speed)  # (2D, Ma)
    starts = b.basis_matrix(torch.zeros(1, dtype=b.dtype), dz_dt=b.phase_speed)

    def gaps(w):  # (N, D*J) -> (N, 2D) position and velocity gaps
        w = w.reshape(w.shape[0], D, -1)
        left = w[:, :, :Ja].reshape(w.shape[0], -1) @ ends.T
        right = w[:, :, Ja:].reshape(w.shape[0], -1) @ starts.T
        return left - right

    z = linear_phase(201, dtype=seq.dtype)
    scale = float(seq.marginals(z)[0].abs().max())
    mean_gap = gaps(seq.mu_w[None])[0]
    sample_gap = gaps(seq.sample_weights(n, torch.Generator().manual_seed(0)))
    return {
        "path_scale_mm": scale,
        "mean_position_gap": float(mean_gap[:D].abs().max()) / scale,
        "mean_velocity_gap": float(mean_gap[D:].abs().max()) / scale,
        "samples_position_gap": float(sample_gap[:, :D].abs().max()) / scale,
        "samples_velocity_gap": float(sample_gap[:, D:].abs().max()) / scale,
    }


def sequencing_and_scaling() -> tuple[dict, dict, dict]:
    heee = promp_from_distribution(run(compose("task=letter", *QUIET)).result.final)
    angle_problem = build_problem(compose("task=letter", "task.shape=Angle", "scene=empty", *QUIET))
    angle = promp_from_distribution(angle_problem.demo_dist)
    rows_seq = []
    for fade in (None, 0.2):
        seq = sequence(heee, angle, fade=fade)
        row = {
            "first": "heee (optimised)",
            "second": "Angle (demos)",
            "fade": fade,
            **_junction(seq, heee, angle),
        }
        # the second letter against alone: spread, and how far its mean moved after the
        # first half of it (conditioning moves all of it, a fade only its start)
        z = linear_phase(101, dtype=seq.dtype)
        split = seq.basis.split
        m_seq, var_seq = seq.marginals(split + (1.0 - split) * z)
        m_alone, var_alone = angle.marginals(z)
        row["second_max_std_in_sequence_mm"] = float(var_seq.sqrt().max())
        row["second_max_std_alone_mm"] = float(var_alone.sqrt().max())
        row["second_half_mean_moved_mm"] = float((m_seq - m_alone)[50:].norm(dim=-1).max())
        rows_seq.append(row)
    seq = sequence(heee, angle)
    T = 41  # noqa: N806
    slow = heee.time_scaled(2.0)
    t = torch.linspace(0.0, slow.duration, 2 * T - 1, dtype=heee.dtype)
    m_slow, _ = slow.trajectory_distribution(t / slow.duration, dz_dt=slow.phase_speed)
    m, _ = heee.trajectory_distribution(linear_phase(T, dtype=heee.dtype), dz_dt=heee.phase_speed)
    D = heee.n_dofs  # noqa: N806
    row_scale = {
        "factor": 2.0,
        "duration_s": slow.duration,
        "path_max_abs_error_mm": float((m_slow[::2, :D] - m[:, :D]).abs().max()),
        "velocity_max_abs_error_mm_s": float((m_slow[::2, D:] - m[:, D:] / 2).abs().max()),
        "velocity_ratio_median": float((m_slow[::2, D:] / m[:, D:]).median()),
    }
    return rows_seq, row_scale, {"seq": seq, "heee": heee, "slow": slow}


def _figure(co: dict, switch: dict, extra: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 4, figsize=(20, 4.6), layout="constrained")
    ax = axes[0]
    T = co["_T"]  # noqa: N806
    g = torch.Generator().manual_seed(0)
    sdf = co["_sdf"]
    xs = torch.stack(
        torch.meshgrid(torch.linspace(-50, 15, 260), torch.linspace(-35, 30, 260), indexing="xy"),
        -1,
    ).double()
    ax.contourf(xs[..., 0], xs[..., 1], sdf(xs).numpy(), levels=[-1e9, 0], colors=["0.6"])
    for p, color, name in (
        (co["_promps"][0], "tab:blue", "around circle 1"),
        (co["_promps"][1], "tab:green", "around circle 2"),
        (co["_product"], "tab:orange", "product"),
        (co["_superposed"], "black", "superposed on the demos"),
    ):
        x = trajectory_gaussian(p, T).sample(20, g).numpy()
        for j in range(x.shape[0]):
            ax.plot(
                x[j, :, 0],
                x[j, :, 1],
                color=color,
                lw=0.6,
                alpha=0.5,
                label=name if j == 0 else None,
            )
    ax.set(title="co-activation (1, 1) of two heee primitives", xlabel="x [mm]", ylabel="y [mm]")
    ax.set_aspect("equal")
    ax.legend(fontsize="x-small")
    st, T2 = switch["_stage"], switch["_T"]  # noqa: N806
    ax = axes[1]
    for key, color in (("box_2", "navy"), ("box_4", "purple")):
        m = trajectory_gaussian(st.conditioned[key], T2).mean.numpy()
        ax.plot(
            m[:, 0], m[:, 1], "--", color=color, lw=2, label=f"mean given {key.replace('_', ' ')}"
        )
    blended = trajectory_gaussian(next(iter(st.blended.values())), T2)
    x = blended.sample(30, g).numpy()
    for j in range(x.shape[0]):
        ax.plot(x[j, :, 0], x[j, :, 1], color="tab:blue", lw=0.5, alpha=0.4)
    ax.plot(blended.mean[:, 0], blended.mean[:, 1], "k-", lw=2, label="blend mean")
    ax.set(
        title="pick-and-place D: box 2 -> box 4 at phase 0.5 (top view)",
        xlabel="x [m]",
        ylabel="y [m]",
    )
    ax.legend(fontsize="x-small")
    ax = axes[2]
    seq = extra["seq"]
    z = linear_phase(301, dtype=seq.dtype)
    x = seq.sample(15, z, g, noise=False).numpy()
    for j in range(x.shape[0]):
        ax.plot(x[j, :, 0], x[j, :, 1], color="tab:blue", lw=0.6, alpha=0.5)
    m = seq.marginals(z)[0].numpy()
    ax.plot(m[:, 0], m[:, 1], "k-", lw=2, label="mean")
    split = int(np.searchsorted(z.numpy(), seq.basis.split))
    ax.plot(m[split, 0], m[split, 1], "o", color="tab:orange", label="junction")
    ax.set(title="sequence: heee, then Angle", xlabel="x [mm]", ylabel="y [mm]")
    ax.set_aspect("equal")
    ax.legend(fontsize="x-small")
    ax = axes[3]
    for p, style, name in (
        (extra["heee"], "-", "original (1 s)"),
        (extra["slow"], "--", "time_scaled(2)"),
    ):
        t = torch.linspace(0.0, p.duration, 201, dtype=p.dtype)
        mean, _ = p.trajectory_distribution(t / p.duration, dz_dt=p.phase_speed)
        ax.plot(t, mean[:, 2], style, color="tab:blue", label=f"x velocity, {name}")
        ax.plot(t, mean[:, 3], style, color="tab:red", label=f"y velocity, {name}")
    ax.set(title="time scaling: velocities over time", xlabel="t [s]", ylabel="velocity [mm/s]")
    ax.legend(fontsize="x-small")
    fig.savefig(path, dpi=90)
    plt.close(fig)


CO_COLUMNS = [
    ("seed", "seed"),
    ("primitive", "primitive"),
    ("free", "collision-free: circle 1 / circle 2 / both"),
    ("offset", "mean from the demos' mean [mm]"),
    ("jerk", "jerk ratio"),
]
CO_NAMES = {
    "first": "around circle 1 alone",
    "second": "around circle 2 alone",
    "product": "product (1, 1) (`coactivate`)",
    "superposed": "superposed on the demos (`superpose`)",
}


def _co_cells(r: dict) -> list[dict]:
    """A co-activation run as one row per primitive."""
    return [
        {
            "seed": r["seed"],
            "primitive": label,
            "free": " / ".join(f"{r[f'{key}_free_{k}']:.3f}" for k in (1, 2))
            + f" / {r[f'{key}_free']:.3f}",
            "offset": r[f"{key}_mean_offset_mm"],
            "jerk": r[f"{key}_jerk_ratio"],
        }
        for key, label in CO_NAMES.items()
    ]


def main() -> None:
    torch.set_num_threads(1)
    co_rows = [coactivation(s) for s in SEEDS]
    placements = [
        {k: v for k, v in coactivation(s, ph).items() if not k.startswith("_")}
        for ph in PLACEMENTS[:-1]
        for s in SEEDS
    ] + [{k: v for k, v in r.items() if not k.startswith("_")} for r in co_rows]
    switch_rows = [goal_switch(s, joint) for joint in (False, True) for s in SEEDS]
    rows_seq, row_scale, extra = sequencing_and_scaling()
    _figure(co_rows[0], switch_rows[0], extra, HERE / "promp_operations.png")

    def public(rows):
        return [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]

    report = {
        "machine": machine_info(),
        "source": source_fingerprint(),
        "coactivation": public(co_rows),
        "placements": placements,
        "goal_switch": public(switch_rows),
        "sequence": rows_seq,
        "time_scaling": row_scale,
    }
    (HERE / "promp_operations.json").write_text(json.dumps(report, indent=2) + "\n")
    md = [
        "# ProMP operations on optimised primitives",
        "",
        "Written by `benchmarks/promp_operations.py` (issue 17); the method and the bars are",
        "in its docstring. Figure: `promp_operations.png`.",
        "",
        "## Co-activation of two heee primitives, each optimised around its own circle",
        "",
        "Collision-free rate of 1000 samples against circle 1 / circle 2 / both (circles on",
        "the demo mean at phases 0.375 and 0.7, r = 3 mm), the mean's largest distance from",
        "the demos' mean [mm] and the jerk ratio against the demos' samples. The product",
        "averages each detour with the other primitive's undisturbed path; `superpose` applies",
        "both primitives' changes to the demos' ProMP.",
        "",
        markdown_table([c for r in public(co_rows) for c in _co_cells(r)], CO_COLUMNS),
        "",
        "Circle placements (phases on the demo mean): the two detours overlap in time for",
        "0.375 / 0.7 (the first primitive shifts steps 6-26 of 41, the second 16-40, and",
        "where both shift the shifts add); farther apart they do not. Collision-free against",
        "both circles:",
        "",
        markdown_table(
            [
                {
                    "phases": " / ".join(f"{p:g}" for p in r["phases"]),
                    "seed": r["seed"],
                    "product": r["product_free"],
                    "superposed": r["superposed_free"],
                }
                for r in placements
            ],
            [
                ("phases", "circles at phases"),
                ("seed", "seed"),
                ("product", "product (1, 1)"),
                ("superposed", "superposed"),
            ],
        ),
        "",
        "## Goal switch: pick-and-place D, box 2 -> box 4 at phase 0.5",
        "",
        markdown_table(
            public(switch_rows),
            [
                ("space", "space"),
                ("seed", "seed"),
                ("collision_free_rate", "blend collision-free"),
                ("goal_error_m", "end error to box 4 [m]"),
                ("start_error_m", "start error to the grasp [m]"),
                ("max_step_ratio", "max step ratio"),
                ("jerk_ratio", "jerk ratio (vs the demos' blend)"),
                ("box_2_free", "box 2 collision-free"),
                ("box_4_free", "box 4 collision-free"),
                ("seconds", "job [s]"),
            ],
        ),
        "",
        "## Sequence: heee (optimised), then Angle (demos)",
        "",
        "Gaps at the junction over the path scale (the mean's largest |coordinate|), of the",
        "mean and of 1000 samples, in position and velocity; the second letter's largest std",
        "in the sequence and alone, and how far its mean moved in its second half.",
        "`fade=None`: the second conditioned on the first's end state; `fade=0.2`: the",
        "difference absorbed over the first 20 % of the second. Acceleration is not matched.",
        "",
        markdown_table(
            rows_seq,
            [
                ("fade", "fade"),
                ("mean_position_gap", "mean position gap"),
                ("mean_velocity_gap", "mean velocity gap"),
                ("samples_position_gap", "samples position gap"),
                ("samples_velocity_gap", "samples velocity gap"),
                ("second_max_std_in_sequence_mm", "second's std in the sequence [mm]"),
                ("second_max_std_alone_mm", "alone [mm]"),
                ("second_half_mean_moved_mm", "its mean moved, second half [mm]"),
            ],
        ),
        "",
        "## Time scaling by 2 (heee)",
        "",
        f"Path error {row_scale['path_max_abs_error_mm']:.2g} mm, velocity error "
        f"{row_scale['velocity_max_abs_error_mm_s']:.2g} mm/s against half the original's "
        f"(median ratio {row_scale['velocity_ratio_median']:.6f}).",
        "",
    ]
    (HERE / "promp_operations.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
