"""Running experiments/optimize.py in a subprocess, shared by the CLI tests."""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "experiments" / "optimize.py"

# a letter job small enough for a test (~3-4 s, most of it imports)
TINY_LETTER = [
    "task=letter",
    "scene=letter_default",
    "task.points=15",
    "optimizer.iterations=3",
    "optimizer.samples=40",
    "window.size=5",
    "scene.grid_resolution=64",
    "logger.progress=false",
]


def run_cli(args, cwd=REPO, script=SCRIPT, timeout=300):
    """Run the entry point with a clean, single-threaded environment."""
    env = {
        k: v for k, v in os.environ.items() if k not in ("TORCH_DEMOOPT_DEBUG", "HYDRA_FULL_ERROR")
    }
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, str(script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# a pick-and-place job small enough for a test
TINY_PICK = [
    "task=pick_place",
    "optimizer.iterations=2",
    "optimizer.samples=40",
    "scene.grid_resolution=32",
    "logger.progress=false",
]
