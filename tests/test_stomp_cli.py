"""STOMP as a job of the entry point: torch_demoopt/tasks/stomp_run.py, directly and by CLI.

`run_stomp` is called directly on a problem of the letter task (the smooth toy demos,
no LASA needed) and its files are checked against independent computations. The CLI test
(``experiments/optimize.py method=stomp``) runs the same job end to end.
"""

import json
import math

import pytest
import torch
from cli_helpers import run_cli, run_job

from torch_demoopt.baselines.stomp import StompConfig, stomp
from torch_demoopt.config.schema import Config
from torch_demoopt.errors import UserInputError
from torch_demoopt.tasks import build_problem
from torch_demoopt.tasks.stomp_run import (
    STOMP_FORMAT,
    STOMP_METRIC_KEYS,
    load_stomp_result,
    run_stomp,
    stomp_config,
)

PNG = b"\x89PNG\r\n\x1a\n"
OBSTACLE = {"kind": "circle", "center": [0.5, 0.95], "radius": 0.1}


def toy_conf(**stomp_kw) -> Config:
    conf = Config()
    conf.task.name = "letter"
    conf.task.demos = "synthetic:smooth_1d"
    conf.task.points = 15
    conf.scene.obstacles = [dict(OBSTACLE)]
    conf.scene.safety_radius = 0.03
    conf.scene.grid_resolution = 64
    conf.logger.progress = False
    conf.seed = 3
    # set as an attribute: the schema may not have the field yet
    conf.stomp = StompConfig(
        **{"iterations": 6, "rollouts": 8, "noise": "uncorrelated", **stomp_kw}
    )
    return conf


@pytest.fixture(scope="module")
def stomp_run(tmp_path_factory):
    conf = toy_conf()
    problem = build_problem(conf)
    run_dir = tmp_path_factory.mktemp("stomp") / "run"
    _, metrics, _ = run_stomp(conf, problem, run_dir, {"seed": conf.seed, "method": "stomp"})
    return conf, problem, run_dir, metrics


def test_files_and_result_layout(stomp_run):
    conf, problem, run_dir, metrics = stomp_run
    for name in ("trajectory", "curves"):
        assert (run_dir / f"{name}.png").read_bytes()[:8] == PNG
    assert list(run_dir.glob("events.out.tfevents.*"))
    assert not list(run_dir.glob(".*.tmp"))
    raw = torch.load(run_dir / "result.pt", weights_only=True)
    assert raw["format"] == STOMP_FORMAT and raw["method"] == "stomp"
    assert raw["trajectory"].shape == (15, 2) and raw["initial"].shape == (15, 2)
    assert raw["demos"]["covariance"].shape == (30, 30)
    assert raw["stomp"]["rollouts"] == 8 and raw["stomp"]["noise"] == "uncorrelated"
    assert raw["config"] == {"seed": 3, "method": "stomp"}
    assert raw["metrics"] == metrics
    assert set(raw["history"]) >= {"cost/total", "cost/obstacle", "cost/smoothness"}
    assert all(len(v) == raw["iterations"] for v in raw["history"].values())
    assert raw["extra"]["demonstrations"]["positions"].shape == (10, 15, 2)
    assert load_stomp_result(run_dir / "result.pt")["iterations"] == raw["iterations"]
    on_disk = json.loads((run_dir / "metrics.json").read_text())
    assert on_disk == metrics and tuple(on_disk) == (*STOMP_METRIC_KEYS, "units")


def test_same_seed_same_trajectory_as_the_library_call(stomp_run):
    conf, problem, run_dir, _ = stomp_run
    ref = stomp(
        problem.demo_dist,
        problem.reward_fn,
        conf.stomp,
        generator=torch.Generator().manual_seed(conf.seed),
    )
    raw = torch.load(run_dir / "result.pt", weights_only=True)
    torch.testing.assert_close(raw["trajectory"], ref.trajectory, rtol=0, atol=0)
    torch.testing.assert_close(
        raw["history"]["cost/total"], ref.history["cost/total"], rtol=0, atol=0
    )


def test_metrics_match_independent_computations(stomp_run):
    conf, problem, run_dir, m = stomp_run
    raw = torch.load(run_dir / "result.pt", weights_only=True)
    x = raw["trajectory"].double()
    d = problem.demo_dist
    # log-density of N(mu, Sigma) written out with a solve, not TrajectoryGaussian.log_prob
    r = (x - d.mean).reshape(-1)
    cov = d.covariance
    logdet = torch.linalg.slogdet(cov)[1]
    logp = -0.5 * (r @ torch.linalg.solve(cov, r) + logdet + r.numel() * math.log(2 * math.pi))
    torch.testing.assert_close(m["demo_log_likelihood"], float(logp), rtol=1e-9, atol=1e-9)
    dev = max(math.dist(a, b) for a, b in zip(x.tolist(), d.mean.tolist(), strict=True))
    torch.testing.assert_close(m["mean_max_deviation"], dev, rtol=1e-12, atol=1e-12)
    jerk = [
        (x[t + 3, k] - 3 * x[t + 2, k] + 3 * x[t + 1, k] - x[t, k]) ** 2
        for t in range(15 - 3)
        for k in range(2)
    ]
    jerk = float(sum(jerk) / len(jerk))
    torch.testing.assert_close(m["jerk"], jerk, rtol=1e-10, atol=0.0)
    y = d.sample(1000, torch.Generator().manual_seed(conf.seed + 1))
    jy = (y[:, 3:] - 3 * y[:, 2:-1] + 3 * y[:, 1:-2] - y[:, :-3]).square().mean()
    torch.testing.assert_close(m["jerk_ratio"], jerk / float(jy), rtol=1e-10, atol=0.0)
    exact = problem.scene.analytic_sdf(x)  # (T,)
    assert m["collision_free_rate"] == float(bool((problem.sdf(x) > 0).all()))
    assert m["safety_free_rate"] == float(bool((problem.sdf(x) > 0.03).all()))
    # the grid field agrees with the exact distance along the trajectory
    torch.testing.assert_close(problem.sdf(x), exact, rtol=0, atol=0.02)
    assert m["kl_to_demos"] is None and m["variance_ratio_far"] is None
    assert m["iterations"] == raw["iterations"] == len(raw["history"]["cost/total"])
    assert m["method"] == "stomp" and m["converged"] == (m["status"] == "converged")


def test_stomp_reduces_the_cost_of_a_colliding_start(tmp_path):
    # the demo mean runs through the obstacle; 30 iterations of STOMP push it out
    conf = toy_conf(iterations=30, rollouts=20, noise="correlated")
    conf.logger.figures = False
    conf.logger.tensorboard = False
    problem = build_problem(conf)
    assert float(problem.reward_fn(problem.demo_dist.mean[None]).sum()) < 0
    run_stomp(conf, problem, tmp_path, {})
    h = load_stomp_result(tmp_path / "result.pt")["history"]["cost/obstacle"]
    first_cost = -float(problem.reward_fn(problem.demo_dist.mean[None]).sum())
    assert float(h[-1]) < 0.5 * first_cost
    assert not list(tmp_path.glob("events.out.tfevents.*"))
    assert not list(tmp_path.glob("*.png"))


def test_bad_stomp_parameter_names_the_key_and_writes_nothing(tmp_path):
    conf = toy_conf(rollouts=1)
    problem = build_problem(conf)
    with pytest.raises(UserInputError, match=r"stomp\.rollouts"):
        run_stomp(conf, problem, tmp_path, {})
    assert not (tmp_path / "metrics.json").exists() and not (tmp_path / "result.pt").exists()


def test_stomp_config_accepts_dataclass_mapping_none():
    assert stomp_config(None) == StompConfig()
    assert stomp_config({"rollouts": 5}).rollouts == 5
    cfg = StompConfig(h=3.0)
    assert stomp_config(cfg) is cfg
    with pytest.raises(UserInputError, match="rolouts"):
        stomp_config({"rolouts": 5})
    with pytest.raises(UserInputError, match="StompConfig"):
        stomp_config(3)


def test_load_stomp_result_refuses_other_files(tmp_path):
    path = tmp_path / "result.pt"
    torch.save({"format": "torch_demoopt.result", "version": 1}, path)
    with pytest.raises(UserInputError, match="load_result"):
        load_stomp_result(path)
    with pytest.raises(UserInputError, match="no such result file"):
        load_stomp_result(tmp_path / "missing.pt")


# ------------------------------------------------------------------------------ the CLI
TINY = [
    "task=letter",
    "scene=empty",
    "task.demos=synthetic:smooth_1d",
    "task.points=15",
    f"scene.obstacles=[{{kind: circle, center: {OBSTACLE['center']}, radius: 0.1}}]",
    "scene.safety_radius=0.03",
    "scene.grid_resolution=48",
    "logger.progress=false",
    "logger.figures=false",
    "method=stomp",
    "stomp.iterations=4",
    "stomp.rollouts=6",
    "stomp.noise=uncorrelated",
]


def test_cli_method_stomp_end_to_end(tmp_path):
    """The entry point's job with method=stomp (in this process: `cli_helpers.run_job`)."""
    run_dir = tmp_path / "run"
    proc = run_job([*TINY, f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert tuple(metrics) == (*STOMP_METRIC_KEYS, "units")
    assert metrics["method"] == "stomp" and metrics["iterations"] <= 4
    assert metrics["collision_free_rate"] in (0.0, 1.0)
    res = load_stomp_result(run_dir / "result.pt")
    assert res["trajectory"].shape == (15, 2)
    assert res["stomp"]["rollouts"] == 6 and res["config"]["method"] == "stomp"
    assert list(run_dir.glob("events.out.tfevents.*"))
    # the CLI's run is the library call with the same seed and parameters
    conf = toy_conf(iterations=4, rollouts=6)
    conf.seed = 0
    conf.scene.grid_resolution = 48
    problem = build_problem(conf)
    ref = stomp(problem.demo_dist, problem.reward_fn, conf.stomp, torch.Generator().manual_seed(0))
    torch.testing.assert_close(res["trajectory"], ref.trajectory, rtol=0, atol=0)


def test_cli_bad_stomp_value_exits_2(tmp_path):
    run_dir = tmp_path / "run"
    proc = run_cli([*TINY, "stomp.rollouts=1", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "stomp.rollouts" in proc.stderr and "Traceback" not in proc.stderr
    assert not (run_dir / "metrics.json").exists()
