"""Gather the benchmarks' outputs into docs/results.md and the README's summary table.

    .venv/bin/python benchmarks/results.py            # also the last step of `make bench`

Nothing here measures anything: it reads the ``*.json`` / ``*.md`` files the benchmark
scripts of this folder wrote (each says which command made it and on which commit) and

- writes ``docs/results.md``: the summary table, then every benchmark's own report, in the
  order of `REPORTS`, each under a heading with the command that regenerates it;
- replaces the table between ``<!-- results:begin -->`` and ``<!-- results:end -->`` in
  README.md by the same summary table.

So no number is copied by hand: re-run a benchmark, then this script.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = REPO / "docs" / "results.md"
README = REPO / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

#: (report file, title, command) in the order of docs/results.md
REPORTS = (
    ("fidelity.md", "Demo fidelity: ten letter scenes, window sweep, large detour", "fidelity.py"),
    ("robustness.md", "Robustness: 431 letter scenes against CPMP and STOMP", "robustness.py"),
    ("pick_place.md", "Pick-and-place A-D, boxes 1-5 (task space)", "pick_place_table.py"),
    ("joint_space.md", "Joint space: KUKA iiwa 14 and the 2-link arm", "joint_space.py"),
    ("kuka_boxes.md", "The KUKA picks up the ball: five boxes, seeds 0-1", "kuka_boxes.py"),
    ("planar_seeds.md", "The 2-link arm over seeds", "joint_space.py --planar-seeds"),
    ("letters.md", "Ten LASA letters, merges, recovery", "evaluate_letters.py"),
    ("compare_stomp.md", "Against STOMP on the letters", "compare_stomp.py"),
    (
        "compare_stomp_pick_place.md",
        "Against STOMP on pick-and-place",
        "compare_stomp_pick_place.py",
    ),
    ("consensus.md", "Consensus of the coupled windows (gaussian policy)", "consensus.py"),
    (
        "pick_place_global.md",
        "Pick-and-place with the global consensus",
        "pick_place_table.py --consensus global",
    ),
    ("window_sweep.md", "Window size (gaussian policy)", "sweep_window.py"),
    ("warm_start.md", "Warm starts and the online loop", "warm_start.py"),
    ("sdf_update.md", "Incremental point-cloud distance field", "sdf_update.py"),
    ("pick_place_timing.md", "Conditioning and scene timing", "pick_place_timing.py"),
    (
        "promp_operations.md",
        "Combining primitives: products, goal switches, sequences",
        "promp_operations.py",
    ),
)


def _load(name: str):
    path = HERE / name
    return json.loads(path.read_text()) if path.is_file() else None


def _span(values, fmt="{:.2f}") -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "n/a"
    lo, hi = min(values), max(values)
    return (
        fmt.format(lo) if fmt.format(lo) == fmt.format(hi) else f"{fmt.format(lo)}-{fmt.format(hi)}"
    )


def _median(values, fmt="{:.2f}") -> str:
    values = [v for v in values if v is not None]
    return fmt.format(statistics.median(values)) if values else "n/a"


def summary_rows() -> list[list[str]]:
    """One row per headline result, each from the JSON a benchmark wrote."""
    rows = []
    fid = _load("fidelity.json")
    if fid:
        ours = [r for r in fid["letters"] if r["method"] == "deformation"]
        rows.append(
            [
                f"{len(ours)} LASA letters, obstacle on the demo mean",
                f"min {min(r['free'] for r in ours):.3f}",
                _span([r["kl"] for r in ours], "{:.0f}"),
                _span([r["jerk"] for r in ours]),
                f"median {_median([r['var_distant'] for r in ours], '{:.3f}')}",
                f"median {_median([r['seconds'] for r in ours])} s",
                "`fidelity.md`",
            ]
        )
    rob = _load("robustness.json")
    if rob:
        s = next(r for r in rob["summary"] if r["method"] == "ours")
        rows.append(
            [
                f"{s['run']} letter scenes (30 shapes x obstacle place and size)",
                f"min {s['min_free']:.3f}; all bars met in {100 * s['meet_all']:.1f} %",
                f"median {s['median_kl']:.0f}",
                f"median {s['median_jerk']:.2f}",
                f"median {s['median_var_distant']:.3f}",
                f"median {s['median_seconds']:.2f} s",
                "`robustness.md`",
            ]
        )
    pp = _load("pick_place.json")
    if pp:
        opt = [r for r in pp["optimised"] if r["source"] == "primitives" and r["setting"] != "A"]
        rows.append(
            [
                "pick-and-place B-D, task space",
                f"min {min(r['collision_free'] for r in opt):.3f}",
                _span([r["kl_to_demos"] for r in opt], "{:.1f}"),
                _span([r["jerk_ratio"] for r in opt]),
                _span([r["variance_kept"] for r in opt]) + " (all steps)",
                f"median {_median([r['seconds'] for r in opt])} s",
                "`pick_place.md`",
            ]
        )
        cond = [r for r in pp["conditioned"] if r["source"] == "primitives" and r["setting"] != "A"]
        goal = max(r["goal_error"] for r in cond)
        rows.append(
            [
                f"its ProMP conditioned on boxes 1-5 (goal error <= {1e3 * goal:.2g} mm)",
                f"min {min(r['collision_free'] for r in cond):.3f}",
                _span([r["kl_to_demos"] for r in cond], "{:.1f}"),
                _span([r["jerk_ratio"] for r in cond]),
                "",
                f"{_median([r.get('condition_ms') for r in opt], '{:.1f}')} ms per query",
                "`pick_place.md`",
            ]
        )
    js = _load("joint_space.json")
    if js and "kuka_joint" in js:
        k = js["kuka_joint"]
        rows.append(
            [
                "KUKA iiwa 14, joint space, A-D (whole arm)",
                f"min {min(r['collision_free_rate'] for r in k.values()):.3f}",
                _span([r["kl_to_demos"] for r in k.values()], "{:.0f}"),
                _span([r["jerk_ratio"] for r in k.values()]) + " (joints)",
                _span([r.get("variance_ratio_distant") for r in k.values()]),
                _span([r["optimize_seconds"] for r in k.values()], "{:.0f}") + " s (optimisation)",
                "`joint_space.md`",
            ]
        )
    kb = _load("kuka_boxes.json")
    if kb:
        runs = [r for r in kb["runs"] if r["design"] == "default"]
        boxes = [b for r in runs for b in r["boxes"].values() if b["reachable"]]
        ends = [max(b["ee_goal_error"], b["ee_start_error"]) for b in boxes]
        rows.append(
            [
                f"its ProMPs conditioned on boxes 1-5, seeds 0-1 ({len(boxes)} reachable; "
                f"at the box and the grasp within {1e3 * max(ends):.1f} mm)",
                f"min {min(b['collision_free_rate'] for b in boxes):.3f}",
                "",
                _span([b["jerk_ratio"] for b in boxes]) + " (joints)",
                "",
                _span([r["wall_seconds"] for r in runs], "{:.0f}") + " s (run, 5 boxes)",
                "`kuka_boxes.md`",
            ]
        )
    ops = _load("promp_operations.json")
    if ops:
        sw = ops["goal_switch"]
        rows.append(
            [
                "goal switch box 2 -> 4 mid-motion, D (task space; KUKA joint space)",
                f"min {min(r['collision_free_rate'] for r in sw):.3f}",
                "",
                _span([r["jerk_ratio"] for r in sw]),
                "",
                f"max step ratio <= {max(r['max_step_ratio'] for r in sw):.2f}",
                "`promp_operations.md`",
            ]
        )
    res = _load("results.json")
    if res:
        t = {r["problem"]: r for r in res["timing"]}
        if "letter" in t and "3d" in t:
            rows.append(
                [
                    "speed of the default job's optimiser, to convergence",
                    "",
                    "",
                    "",
                    "",
                    f"letter {t['letter']['seconds_per_run_median']:.2f} s, "
                    f"3-D {t['3d']['seconds_per_run_median']:.2f} s",
                    "`results.json` (`run.py`)",
                ]
            )
    return rows


def summary_table() -> str:
    head = [
        "problem",
        "collision-free (1000 samples)",
        "KL(q‖d) [nats]",
        "jerk ratio q/d",
        "variance kept far from obstacles",
        "time",
        "report",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in summary_rows()]
    return "\n".join(lines)


def _demote(text: str) -> str:
    """A report's headings one level down (its title becomes a section of results.md)."""
    out = []
    fence = False
    for line in text.splitlines():
        if line.startswith("```"):
            fence = not fence
        out.append("#" + line if line.startswith("#") and not fence else line)
    return "\n".join(out)


def results_md() -> str:
    parts = [
        "# Results",
        "",
        "Generated by `benchmarks/results.py` (the last step of `make bench`) from the reports "
        "the benchmark scripts wrote into `benchmarks/`; do not edit by hand: re-run a "
        "benchmark, then `benchmarks/results.py`. Each section names the command that "
        "regenerates it; each report records the commit and machine it was measured on.",
        "",
        "## Summary",
        "",
        summary_table(),
        "",
        "Collision-free: the lowest rate over the scenes of a row, of 1000 samples of the "
        "optimised distribution (joint space: every collision sphere of the arm). KL: to the "
        "demonstrations' distribution d, over the whole trajectory. Jerk ratio: mean squared "
        "third difference of q's samples over d's (1 = as smooth as the demos). Variance "
        "kept: q's variance over d's where the demo mean is far from every obstacle "
        "(`variance_ratio_distant`, torch_demoopt/metrics.py).",
        "",
        "## Contents",
        "",
    ]
    present = [(f, t, c) for f, t, c in REPORTS if (HERE / f).is_file()]
    parts += [f"- [{t}](#{_anchor(t)})" for _, t, _ in present]
    for name, title, command in present:
        body = (HERE / name).read_text().strip()
        lines = body.splitlines()
        if lines and lines[0].startswith("# "):  # the report's own title: ours replaces it
            body = "\n".join(lines[1:]).strip()
        parts += [
            "",
            f"## {title}",
            "",
            f"`OMP_NUM_THREADS=1 .venv/bin/python benchmarks/{command}` "
            f"(report `benchmarks/{name}`)",
            "",
            _demote(body),
        ]
    return "\n".join(parts) + "\n"


def _anchor(title: str) -> str:
    keep = "".join(ch for ch in title.lower() if ch.isalnum() or ch in " -")
    return keep.replace(" ", "-")


def update_readme(table: str) -> bool:
    """Replace the README's summary table; False when the markers are missing."""
    text = README.read_text()
    if BEGIN not in text or END not in text:
        return False
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    README.write_text(f"{head}{BEGIN}\n{table}\n{END}{tail}")
    return True


def main() -> None:
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(results_md())
    table = summary_table()
    found = update_readme(table)
    print(table)
    print(f"\nwrote {RESULTS.relative_to(REPO)}" + ("; README summary updated" if found else ""))


if __name__ == "__main__":
    main()
