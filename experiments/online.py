"""Online re-optimisation while an obstacle moves (the Hydra entry point of the demo).

    python experiments/online.py                      # sphere sweeping under the lift, setting A
    python experiments/online.py online.budget=0.05 online.rate=20
    python experiments/online.py 'online.path_start=[-0.45,0.24,0.30]' \
        'online.path_end=[0.45,0.24,0.30]' online.scenario="sphere through the lift"
    python experiments/online.py scene=pick_place_c    # the moving sphere over setting C
    python experiments/online.py online.scene_source=point_cloud   # depth camera -> grid field

The job is `torch_demoopt.run_online` (torch_demoopt/pipeline/online.py, whose docstring
says what it does and which files it writes into outputs/online/<date>/<time>/). Errors
are reported as by experiments/optimize.py (one line, exit code 2 or 3).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torch_demoopt.cli import run_guarded
from torch_demoopt.config import register_configs
from torch_demoopt.pipeline.online import BAR, run_online

register_configs()
log = logging.getLogger(__name__)


@hydra.main(config_path="../conf", config_name="online", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    m = run_guarded(lambda: run_online(cfg, run_dir).metrics, run_dir, ("metrics.json",))
    if m is None:  # failed inside a sweep: recorded in its folder, the sweep goes on
        return
    log.info(
        "%d updates: max %.0f ms (budget %.0f ms), collision-free >= %.2f at %.0f%% of them -> %s",
        m["updates"],
        1e3 * m["seconds_max"],
        1e3 * m["budget_seconds"],
        BAR,
        100 * m["collision_free_fraction"],
        run_dir,
    )


if __name__ == "__main__":
    main()
