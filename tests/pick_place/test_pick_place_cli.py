"""experiments/optimize.py's job on a tiny pick-and-place config, end to end (in this
process, `cli_helpers.run_job`): the ProMP stage's metrics, result entries and figures."""

import json
import math

import pytest
import torch
from cli_helpers import run_job

from torch_demoopt.metrics import CONDITIONED_KEYS, METRIC_KEYS
from torch_demoopt.promp import ProMP

TINY = [
    "optimizer.iterations=3",
    "optimizer.samples=40",
    "scene.grid_resolution=32",
    "logger.progress=false",
    "promp.samples=100",
]


def no_nan(token):
    raise AssertionError(f"metrics.json holds {token}")


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("pp") / "run"
    proc = run_job([*TINY, "promp.condition_on=[2,4]", f"hydra.run.dir={run_dir}"], run_dir.parent)
    assert proc.returncode == 0, proc.stderr
    return run_dir


def test_metrics_hold_the_conditioned_boxes(default_run):
    m = json.loads((default_run / "metrics.json").read_text(), parse_constant=no_nan)
    assert tuple(m) == (*METRIC_KEYS, "conditioned", "units")
    assert list(m["conditioned"]) == ["box_2", "box_4"]
    for box in m["conditioned"].values():
        assert tuple(box) == CONDITIONED_KEYS
        assert 0.0 <= box["collision_free_rate"] <= 1.0
        assert box["goal_error"] < 0.01  # conditioned on the box with a 1 mm observation
        assert math.isfinite(box["kl_to_demos"]) and box["kl_to_demos"] >= 0


def test_result_holds_loadable_promps_and_figures_exist(default_run):
    raw = torch.load(default_run / "result.pt", weights_only=True)
    assert raw["config"]["task"]["name"] == "pick_place"
    assert raw["config"]["scene"]["obstacles"][1]["kind"] == "box"  # setting D
    assert raw["config"]["window"]["size"] == "3/15"
    promp = raw["extra"]["promp"]
    assert set(promp["conditioned"]) == {"box_2", "box_4"}
    p = ProMP.from_state_dict(promp["conditioned"]["box_4"])
    end = p.marginals(torch.tensor([1.0], dtype=torch.float64))[0][0]
    torch.testing.assert_close(end, promp["goals"]["box_4"], rtol=0, atol=0.01)
    assert raw["extra"]["demonstrations"]["positions"].shape == (9, 15, 3)
    for name in ("demos", "dofs", "samples", "curves", "promp_dofs", "views"):
        assert (default_run / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    assert list(default_run.glob("events.out.tfevents.*"))


def test_scene_from_a_point_cloud_runs_end_to_end(tmp_path):
    from torch_demoopt.scene.depth_camera import PinholeCamera, synthetic_scan
    from torch_demoopt.scene.point_cloud import save_point_cloud
    from torch_demoopt.scene.primitives import Box

    table = Box((0.0, 0.25, -0.02), (0.9, 0.8, 0.04))
    wall = Box((0.0, 0.24, 0.17), (0.72, 0.08, 0.34))
    cloud = save_point_cloud(
        tmp_path / "scan.npy", synthetic_scan([table, wall], PinholeCamera(width=160, height=120))
    )
    run_dir = tmp_path / "run"
    proc = run_job(
        [
            *TINY,
            "scene=from_point_cloud",
            f"scene.path={cloud}",
            "logger.figures=false",
            "logger.tensorboard=false",
            f"hydra.run.dir={run_dir}",
        ],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((run_dir / "metrics.json").read_text(), parse_constant=no_nan)
    assert list(m["conditioned"]) == ["box_4"]


@pytest.mark.parametrize(
    "override, expect",
    [("promp.condition_on=[7]", "promp.condition_on"), ("scene=from_point_cloud", "scene.path")],
)
def test_bad_pick_place_input_fails_before_optimising(tmp_path, override, expect):
    run_dir = tmp_path / "run"
    proc = run_job([*TINY, override, f"hydra.run.dir={run_dir}"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ")
    assert expect in proc.stderr and "Traceback" not in proc.stderr
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "result.pt").exists()
