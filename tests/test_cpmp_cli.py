"""CPMP as the optimiser of the entry point: torch_demoopt/tasks/cpmp_run.py, directly and
by CLI (``experiments/optimize.py method=cpmp``).

The problem is the letter task on the smooth toy demos (no LASA needed): their x is the
phase itself, so only y can move past the circle. The circle sits just off the demos' mean
path: centred on it, the distance's gradient vanishes there and CPMP ends "infeasible" at
that symmetric point (baselines/cpmp.py, Limits).
"""

import json

import pytest
import torch
from cli_helpers import run_cli, run_job
from torch.testing import assert_close

from torch_demoopt.baselines.cpmp import CPMPConfig, constrained_promp, fit_demos_promp
from torch_demoopt.config.schema import Config
from torch_demoopt.errors import UserInputError
from torch_demoopt.io import load_result
from torch_demoopt.metrics import METRIC_KEYS
from torch_demoopt.optim.optimize import HISTORY_TAGS, WindowConfig
from torch_demoopt.promp.pipeline import trajectory_gaussian
from torch_demoopt.tasks import build_problem
from torch_demoopt.tasks.cpmp_run import MONITOR_SAMPLES, cpmp_optimization, cpmp_record

OBSTACLE = {"kind": "circle", "center": [0.45, 0.9], "radius": 0.1}
SMALL = dict(n_basis=6, outer_iterations=8, inner_iterations=30)
CPMP_TAGS = tuple(
    f"cpmp/{k}"
    for k in (
        "kl",
        "max_violation",
        "max_probability",
        "rho",
        "multiplier_max",
        "inner_iterations",
    )
)


def toy_problem(grid_resolution=48, dtype="float64"):
    conf = Config()
    conf.dtype = dtype
    conf.task.name = "letter"
    conf.task.demos = "synthetic:smooth_1d"
    conf.task.points = 15
    conf.scene.obstacles = [dict(OBSTACLE)]
    conf.scene.safety_radius = 0.03
    conf.scene.grid_resolution = grid_resolution
    return build_problem(conf)


@pytest.fixture(scope="module")
def wrapped():
    problem = toy_problem()
    calls = []
    result, res = cpmp_optimization(
        problem.demos.positions,
        problem.demo_dist,
        problem.reward_fn,
        problem.sdf,
        0.03,
        CPMPConfig(**SMALL),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
        callback=lambda it, stats, x: calls.append((it, dict(stats), x.shape)),
    )
    return problem, result, res, calls


# ------------------------------------------------------------------ the adapter
def test_final_is_the_cpmp_solution(wrapped):
    problem, result, res, _ = wrapped
    ref = constrained_promp(problem.demos.positions, problem.sdf, CPMPConfig(**SMALL), 0.03)
    assert res.status == ref.status == result.status
    assert result.iterations == ref.iterations == res.iterations
    # monitoring does not touch the solve: the same numbers as the plain library call
    assert_close(result.final.mean, ref.distribution.mean, rtol=0, atol=0)
    assert_close(result.final.covariance, ref.distribution.covariance, rtol=0, atol=0)
    assert result.demos is problem.demo_dist and result.initial is problem.demo_dist
    assert result.merge.kind == "cpmp" and result.eta is None
    assert 0 < result.seconds == res.seconds


def test_windows_follow_the_configured_layout(wrapped):
    _, result, _, _ = wrapped
    assert result.window_starts.tolist() == list(range(11))  # T=15, S=5, stride 1
    assert result.windows.mean.shape == (11, 5, 2) and result.windows.T == 5
    assert_close(result.windows.mean[3], result.final.mean[3:8], rtol=0, atol=0)
    assert_close(result.windows.covariance[3], result.final.covariance[6:16, 6:16], rtol=0, atol=0)


def test_history_tags_and_values(wrapped):
    problem, result, res, calls = wrapped
    h = result.history
    assert set(h) == set(HISTORY_TAGS) | set(CPMP_TAGS)
    assert all(v.shape == (res.iterations,) and bool(torch.isfinite(v).all()) for v in h.values())
    for key, values in res.history.items():
        assert_close(h[f"cpmp/{key}"], values, rtol=0, atol=0)
    # the KL entries against the iterates themselves (q_{-1}: CPMP's start, the demos' ProMP)
    iterates = []
    constrained_promp(
        problem.demos.positions,
        problem.sdf,
        CPMPConfig(**SMALL),
        0.03,
        callback=lambda it, stats, q: iterates.append(q),
    )
    assert len(iterates) == res.iterations
    d_w = fit_demos_promp(problem.demos.positions, CPMPConfig(**SMALL))
    previous = [trajectory_gaussian(d_w, 15), *iterates[:-1]]
    kl_d = torch.stack([q.kl(problem.demo_dist) for q in iterates])
    kl_step = torch.stack([q.kl(p) for q, p in zip(iterates, previous, strict=True)])
    assert_close(h["kl/demos"], kl_d.double(), rtol=1e-12, atol=0)
    assert_close(h["reps/kl_step"], kl_step.double(), rtol=1e-12, atol=0)
    # the last iterate is the result: its KL to d is the metrics' kl_to_demos
    kl_final = float(result.final.kl(problem.demo_dist))
    assert_close(float(h["kl/demos"][-1]), kl_final, rtol=1e-12, atol=0)
    assert h["reps/eta"].eq(0).all() and h["reps/step_fraction"].eq(1).all()
    assert h["reps/ess"].eq(MONITOR_SAMPLES).all()
    assert bool(((h["reward/free_fraction"] >= 0) & (h["reward/free_fraction"] <= 1)).all())
    assert bool((h["reward/mean"] <= 0).all())  # the obstacle reward is a penalty
    # the callback saw every outer iteration with that iteration's entries and samples
    assert [c[0] for c in calls] == list(range(res.iterations))
    assert all(c[2] == (MONITOR_SAMPLES, 15, 2) for c in calls)
    assert calls[-1][1]["kl/demos"] == float(h["kl/demos"][-1])


def test_same_seed_same_history():
    problem = toy_problem()
    args = (problem.demos.positions, problem.demo_dist, problem.reward_fn, problem.sdf, 0.03)
    cfg = CPMPConfig(n_basis=5, outer_iterations=2, inner_iterations=10)
    a, _ = cpmp_optimization(*args, cfg, generator=torch.Generator().manual_seed(4))
    b, _ = cpmp_optimization(*args, cfg, generator=torch.Generator().manual_seed(4))
    for key in a.history:
        assert_close(a.history[key], b.history[key], rtol=0, atol=0)


def test_float32_follows_the_problem():
    problem = toy_problem(dtype="float32")
    result, _ = cpmp_optimization(
        problem.demos.positions,
        problem.demo_dist,
        problem.reward_fn,
        problem.sdf,
        0.03,
        CPMPConfig(**SMALL),
        WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(0),
    )
    assert result.final.mean.dtype == result.windows.covariance.dtype == torch.float32
    assert all(v.dtype == torch.float64 for v in result.history.values())
    assert all(bool(torch.isfinite(v).all()) for v in result.history.values())


def test_record_is_plain(wrapped):
    _, _, res, _ = wrapped
    rec = cpmp_record(res, 0.03)
    assert rec["config"]["n_basis"] == 6 and rec["safety_radius"] == 0.03
    assert rec["probabilities"].shape == rec["margins"].shape == (15,)
    assert rec["promp"]["mu_w"].shape == (12,) and rec["promp"]["sigma_w"].shape == (12, 12)
    assert rec["status"] == res.status and rec["kl_weights"] == res.kl


def test_bad_inputs_raise_before_the_solve():
    problem = toy_problem(grid_resolution=16)
    args = (problem.demo_dist, problem.reward_fn, problem.sdf, 0.03)
    with pytest.raises(UserInputError, match=r"\(K, T=15, D=2\)"):
        cpmp_optimization(problem.demos.positions[:, :10], *args)
    with pytest.raises(UserInputError, match=r"cpmp\.alpha"):
        cpmp_optimization(problem.demos.positions, *args, CPMPConfig(alpha=0.7))
    with pytest.raises(UserInputError, match=r"window\.size"):
        cpmp_optimization(problem.demos.positions, *args, None, WindowConfig(size="40"))
    with pytest.raises(UserInputError, match="samples"):
        cpmp_optimization(problem.demos.positions, *args, samples=0)


# ------------------------------------------------------------------------------ the CLI
TINY = [
    "task=letter",
    "scene=empty",
    "task.demos=synthetic:smooth_1d",
    "task.points=15",
    f"scene.obstacles=[{{kind: circle, center: {OBSTACLE['center']}, radius: 0.1}}]",
    "scene.safety_radius=0.03",
    "scene.grid_resolution=48",
    "window.size=5",
    "logger.progress=false",
    "logger.figures=false",
    "method=cpmp",
    "cpmp.n_basis=6",
    "cpmp.outer_iterations=8",
    "cpmp.inner_iterations=30",
]


def test_cli_method_cpmp_end_to_end(tmp_path):
    """The entry point's job with method=cpmp (in this process: `cli_helpers.run_job`)."""
    run_dir = tmp_path / "run"
    proc = run_job([*TINY, f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert tuple(metrics) == (*METRIC_KEYS, "units")
    raw = torch.load(run_dir / "result.pt", weights_only=True)
    assert raw["format"] == "torch_demoopt.result" and raw["merge"]["kind"] == "cpmp"
    assert raw["config"]["method"] == "cpmp" and raw["config"]["cpmp"]["n_basis"] == 6
    assert raw["metrics"] == metrics
    assert raw["extra"]["cpmp"]["config"]["outer_iterations"] == 8
    res = load_result(run_dir / "result.pt")
    assert res.final.mean.shape == (15, 2) and res.windows.mean.shape == (11, 5, 2)
    assert set(res.history) == {*HISTORY_TAGS, *CPMP_TAGS, "cost/obstacle"}
    assert all(len(v) == res.iterations == metrics["iterations"] for v in res.history.values())
    assert list(run_dir.glob("events.out.tfevents.*")) and not list(run_dir.glob("*.png"))
    # the CLI's run is the library call with the same parameters (CPMP draws no samples)
    problem = toy_problem()
    ref = constrained_promp(problem.demos.positions, problem.sdf, CPMPConfig(**SMALL), 0.03)
    assert metrics["status"] == ref.status and metrics["iterations"] == ref.iterations
    assert_close(res.final.mean, ref.distribution.mean, rtol=1e-9, atol=1e-12)
    assert_close(res.final.covariance, ref.distribution.covariance, rtol=1e-9, atol=1e-12)
    assert abs(metrics["kl_to_demos_initial"]) < 1e-9  # the start is the demos' ProMP
    assert_close(metrics["kl_to_demos"], float(res.history["kl/demos"][-1]), rtol=1e-12, atol=0)
    # cost/obstacle is eq. 3.2's cost of the monitoring samples: zero where none is penalised
    free = res.history["reward/free_fraction"] == 1
    assert bool((res.history["cost/obstacle"][free] == 0).all())


@pytest.mark.parametrize(
    "args, words",
    [
        (["space=joint", "robot=planar_2link"], "task space only"),
        (["robot=planar_2link"], "no robot"),
        (["init=/nonexistent/result.pt"], "no warm start"),
        (["cpmp.alpha=0.7"], "cpmp.alpha"),
    ],
)
def test_cli_refusals_are_one_line(tmp_path, args, words):
    run_dir = tmp_path / "run"
    proc = run_job([*TINY, *args, f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], lines
    assert "Traceback" not in proc.stderr
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "result.pt").exists()


def test_cli_typo_in_a_cpmp_key_fails(tmp_path):
    proc = run_cli([*TINY, "cpmp.alpah=0.01", f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path)
    assert proc.returncode != 0
    assert "alpah" in proc.stderr and "Traceback" not in proc.stderr


def test_schema_has_the_cpmp_key():
    assert Config().cpmp == CPMPConfig()
