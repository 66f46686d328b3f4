"""Optimise a demonstration distribution around obstacles (the Hydra entry point).

    python experiments/optimize.py              # default: pick-and-place, setting D, box 4
    python experiments/optimize.py task=pick_place scene=pick_place_b promp.condition_on=[2,5]
    python experiments/optimize.py task=pick_place scene=from_point_cloud scene.path=my_scan.ply
    python experiments/optimize.py task=letter task.shape=Worm \
        'scene.obstacles=[{kind: circle, center: [-20, 5], radius: 3}]' optimizer.B=1.0
    python experiments/optimize.py -m task=letter window.size=3,11,21,41 optimizer.B=0.1,1,10
    python experiments/optimize.py task=letter scene=letter_default robot=planar_2link space=joint
    python experiments/optimize.py task=pick_place scene=pick_place_d robot=kuka_iiwa14 space=joint
    python experiments/optimize.py task=pick_place robot=urdf robot.urdf=arm.urdf robot.ee_link=tcp
    python experiments/optimize.py method=stomp task=letter
    python experiments/optimize.py method=cpmp task=letter cpmp.alpha=0.01
    tensorboard --logdir outputs/

The job is `torch_demoopt.run` (torch_demoopt/pipeline/job.py, whose docstring lists the
files it writes into the run's Hydra directory); in Python, ``torch_demoopt.run(
torch_demoopt.compose(<overrides>))`` runs the same job without Hydra.

Errors a user can fix (bad value, missing file, impossible setting) print one line
``error: ...`` on stderr and exit with code 2, without a traceback (torch_demoopt/cli.py);
TORCH_DEMOOPT_DEBUG=1 (or hydra.verbose=true) shows the traceback. Torch runs
single-threaded unless TORCH_DEMOOPT_THREADS says otherwise.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torch_demoopt.cli import run_guarded
from torch_demoopt.config import register_configs
from torch_demoopt.pipeline import run

register_configs()
log = logging.getLogger(__name__)
SUMMARY = (
    "collision_free_rate",
    "safety_free_rate",
    "kl_to_demos",
    "variance_ratio_far",
    "status",
    "optimize_seconds",
)


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = run_guarded(lambda: run(cfg, run_dir).metrics, run_dir, ("result.pt", "metrics.json"))
    if metrics is None:  # failed inside a sweep: recorded in its folder, the sweep goes on
        return
    log.info("%s -> %s", ", ".join(f"{k}={metrics.get(k)}" for k in SUMMARY), run_dir)
    first = [n for n in ("samples.png", "views.png", "ee_paths.png") if (run_dir / n).is_file()]
    if first:  # what to look at (README, "What you get")
        log.info("open %s first; metrics.json has the numbers and their units", " and ".join(first))


if __name__ == "__main__":
    main()
