"""experiments/promp_1d.py (seed Fig. 4.2) runs end to end on a tiny config."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "promp_1d.py"


@pytest.mark.slow
def test_one_command_writes_the_figure_and_metrics(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env.update(OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    run_dir = tmp_path / "run"
    args = [
        "demos=5",
        "points=21",
        "optimizer.iterations=5",
        "optimizer.samples=60",
        "window.size=5",
        "obstacles=[[0.5,1.0,0.1]]",
        "via_points=[[1.0,0.3]]",
        f"hydra.run.dir={run_dir}",
    ]
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert (run_dir / "promp_1d.png").read_bytes()[:4] == b"\x89PNG"
    m = json.loads((run_dir / "metrics.json").read_text())
    (cond,) = m["panel_a"]["conditioned"]
    assert cond["via_point"] == [1.0, 0.3] and cond["via_point_error"] < 0.05
    assert 0.0 <= m["panel_a"]["collision_free_optimised"] <= 1.0
