"""The online loop (tasks/online.py), its demo (experiments/online.py) and ``init=`` of the CLI."""

import json

import pytest
import torch
from cli_helpers import REPO, TINY_PICK, run_cli, run_job

from torch_demoopt.config.schema import OnlineConfig
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.optimize import OptimizerConfig, WindowConfig
from torch_demoopt.scene import Scene
from torch_demoopt.tasks.online import OnlineOptimizer, moving_obstacle_scenes

# warm starts (init=) continue a full-Gaussian policy
WARM = ["optimizer.policy=gaussian", "optimizer.B=1.0"]

ONLINE = REPO / "experiments" / "online.py"
TINY_ONLINE = [
    "optimizer.iterations=3",
    "optimizer.samples=40",
    "online.iterations=3",
    "online.duration=0.3",
    "online.check_samples=100",
    "logger.progress=false",
]


def test_moving_obstacle_scenes_follow_the_path():
    cfg = OnlineConfig(rate=10.0, duration=0.5, path_start=[0, 0, 0], path_end=[1, 2, 0])
    times, scenes = moving_obstacle_scenes([], cfg, 0.01)
    torch.testing.assert_close(times, torch.arange(6, dtype=torch.float64) / 10)
    centers = torch.tensor([s.obstacles[-1].center for s in scenes], dtype=torch.float64)
    expected = torch.stack([times / 0.5, 2 * times / 0.5, 0 * times], -1)
    torch.testing.assert_close(centers, expected)
    with pytest.raises(UserInputError, match="radius"):
        moving_obstacle_scenes([], OnlineConfig(obstacle={"kind": "sphere", "radius": -1}), 0.01)
    with pytest.raises(UserInputError, match="online.budget"):
        OnlineConfig(budget=0).validate()


def test_online_optimizer_keeps_a_distribution_valid_while_a_circle_moves():
    """2-D: a circle slides onto the demonstrations; every update reports what it did."""
    g = torch.Generator().manual_seed(0)
    t = torch.linspace(0, 1, 15, dtype=torch.float64)
    base = torch.stack([10 * t, 5 * torch.sin(torch.pi * t)], -1)
    x = (
        base
        + 0.3
        * torch.randn(6, 1, 2, generator=g, dtype=torch.float64)
        * torch.sin(torch.pi * t)[None, :, None]
    )
    d = fit_trajectory_gaussian(x)
    loop = OnlineOptimizer(
        d,
        safety_radius=0.3,
        online=OnlineConfig(budget=10.0, reserve=0.0, iterations=15, check_samples=200),
        optimizer=OptimizerConfig(policy="gaussian", B=1.0, samples=60, iterations=30),
        window=WindowConfig(size="5"),
        generator=torch.Generator().manual_seed(1),
    )
    far = Scene.from_config([{"kind": "circle", "center": [5.0, 9.0], "radius": 0.5}], 2, 0.3)
    first = loop.initialize(far.analytic_sdf)
    assert first.status in ("converged", "max_iterations")
    up = loop.update(far.analytic_sdf)
    assert up.status == "unchanged" and up.reoptimized == 0  # the scene did not change
    ups = []
    for y in (7.0, 6.5, 6.0):  # the circle moves down towards the demos' top (y = 5)
        scene = Scene.from_config([{"kind": "circle", "center": [5.0, y], "radius": 0.5}], 2, 0.3)
        ups.append(loop.update(scene.analytic_sdf))
    last = ups[-1]
    assert 0 < last.reoptimized < last.windows  # only windows near the circle
    assert last.collision_free >= 0.99
    samples = last.distribution.sample(500, torch.Generator().manual_seed(2))
    assert float((scene.analytic_sdf(samples) > 0).all(-1).double().mean()) >= 0.99
    assert all(u.within_budget for u in ups)


@pytest.mark.slow
def test_online_demo_end_to_end(tmp_path):
    run_dir = tmp_path / "online"
    proc = run_cli([*TINY_ONLINE, f"hydra.run.dir={run_dir}"], script=ONLINE)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("online.json", "online.pt", "online.png", "online.gif", "metrics.json"):
        assert (run_dir / name).is_file(), name
    rows = json.loads((run_dir / "online.json").read_text())
    assert [r["step"] for r in rows] == [1, 2, 3]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["updates"] == 3
    below = [r["step"] for r in rows if r["collision_free_rate"] < metrics["collision_free_bar"]]
    assert [s["step"] for s in metrics["below_bar_steps"]] == below  # reported, not hidden
    assert metrics["collision_free_fraction"] == pytest.approx(1 - len(below) / 3)
    data = torch.load(run_dir / "online.pt", weights_only=True)
    assert data["means"].shape == (3, 15, 3) and data["covariances"].shape == (3, 45, 45)
    assert bool(torch.isfinite(data["covariances"]).all())


@pytest.mark.slow
def test_online_demo_through_the_depth_camera(tmp_path):
    """online.scene_source=point_cloud: scans, an incrementally updated grid field."""
    run_dir = tmp_path / "online"
    args = [*TINY_ONLINE, "online.scene_source=point_cloud", "scene.grid_resolution=32"]
    proc = run_job([*args, "logger.figures=false", f"hydra.run.dir={run_dir}"], online=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads((run_dir / "online.json").read_text())
    assert len(rows) == 3
    assert all(r["sdf_seconds"] > 0 and r["scan_seconds"] > 0 for r in rows)
    assert all(r["seconds"] >= r["sdf_seconds"] for r in rows)  # the update counts it
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["scene_source"] == "point_cloud"


@pytest.mark.slow
@pytest.mark.parametrize(
    "override,word",
    [
        ("online.budget=0", "online.budget"),
        ("scene=from_point_cloud", "online.scene_source"),
        ("online.scene_source=lidar", "online.scene_source"),
        ("robot=kuka_iiwa14", "no robot"),  # was ignored without a word
    ],
)
def test_online_demo_bad_input(tmp_path, override, word):
    run_dir = tmp_path / "online"
    proc = run_job([*TINY_ONLINE, override, f"hydra.run.dir={run_dir}"], online=True)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert word in proc.stderr
    assert not (run_dir / "metrics.json").exists()


@pytest.mark.slow
def test_cli_warm_start_from_a_previous_run(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    proc = run_cli([*TINY_PICK, *WARM, "logger.figures=false", f"hydra.run.dir={a}"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    stored = torch.load(a / "result.pt", weights_only=True)["extra"]["warm_start"]
    assert stored["window_rewards"].dim() == 1 and stored["window_rewards"].numel() > 1
    assert bool((stored["window_rewards"] <= 0).all())  # penalties
    # same scene: nothing to re-optimise, the distribution comes back unchanged
    proc = run_job(
        [*TINY_PICK, *WARM, "logger.figures=false", f"init={a}/result.pt", f"hydra.run.dir={b}"]
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    mb = json.loads((b / "metrics.json").read_text())
    assert mb["status"] == "unchanged" and mb["warm_start"]["reoptimized"] == 0
    ra = torch.load(a / "result.pt", weights_only=True)
    rb = torch.load(b / "result.pt", weights_only=True)
    assert torch.equal(ra["final"]["mean"], rb["final"]["mean"])
    # a moved obstacle: some windows re-optimised, not all
    moved = "scene.obstacles.1.center=[-0.035,0.30,0.15]"
    proc = run_job(
        [
            *TINY_PICK,
            *WARM,
            "logger.figures=false",
            moved,
            f"init={a}/result.pt",
            f"hydra.run.dir={c}",
        ]
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    mc = json.loads((c / "metrics.json").read_text())
    assert 0 < mc["warm_start"]["reoptimized"] < len(stored["window_rewards"])
    # the default (deformation) policy has no warm start: one line says what to use
    proc = run_job([*TINY_PICK, "logger.figures=false", f"init={a}/result.pt"], cwd=tmp_path)
    assert proc.returncode == 2 and "optimizer.policy=gaussian" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["missing", "letter"])
def test_cli_warm_start_bad_init(tmp_path, kind):
    if kind == "missing":
        init, word = tmp_path / "nope" / "result.pt", "no such result file"
    else:
        from cli_helpers import TINY_LETTER

        letter = tmp_path / "letter"
        proc = run_job([*TINY_LETTER, "logger.figures=false", f"hydra.run.dir={letter}"])
        assert proc.returncode == 0, proc.stderr[-2000:]
        init, word = letter / "result.pt", "same task"
    run_dir = tmp_path / "run"
    proc = run_job(
        [*TINY_PICK, *WARM, "logger.figures=false", f"init={init}", f"hydra.run.dir={run_dir}"]
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert word in proc.stderr
    assert not (run_dir / "metrics.json").exists()
