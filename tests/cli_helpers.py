"""Running experiments/optimize.py in a subprocess, and composing its config in process,
shared by the CLI tests."""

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


def compose(overrides):
    """The entry point's config (conf/config.yaml + `overrides`) as a `Config` object."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    from torch_demoopt.config import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return OmegaConf.to_object(hydra_compose("config", overrides=overrides))
