"""`compose`: a run's configuration from the presets in ``conf/`` and overrides, without a
Hydra job (what ``python experiments/optimize.py <overrides>`` would run, as a config).

The same checks as the command line run here: unknown keys and preset names (Hydra's
structured configs), a config group's schema chosen as a preset (``task=base_task``).
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from torch_demoopt.errors import UserInputError

__all__ = ["CONF_DIR", "compose", "conf_dir"]

#: the presets of a source checkout (``conf/`` beside the package)
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def conf_dir() -> Path:
    """The preset directory: ``TORCH_DEMOOPT_CONF`` when set, else the checkout's ``conf/``."""
    path = Path(os.environ.get("TORCH_DEMOOPT_CONF") or CONF_DIR).expanduser().resolve()
    if not (path / "config.yaml").is_file():
        raise UserInputError(
            f"{path}: no config.yaml there; torch_demoopt.compose reads the presets of the "
            "source checkout's conf/ (install with pip install -e .) or of the folder "
            "TORCH_DEMOOPT_CONF names."
        )
    return path


def compose(*overrides: str, config_name: str = "config") -> DictConfig:
    """The configuration ``experiments/optimize.py <overrides>`` runs.

    Args:
        overrides: Hydra overrides as on the command line (``"task=letter"``,
            ``"window.size=11"``, ``"scene.obstacles.0.radius=4"``).
        config_name: ``"config"`` (experiments/optimize.py) or ``"online"``
            (experiments/online.py).
    Returns:
        the composed config (a `DictConfig` over the schema `torch_demoopt.config.Config`),
        to pass to `torch_demoopt.run`; ``OmegaConf.to_object`` gives the schema object.
    Raises:
        UserInputError: an unknown key or preset, a bad value, a schema chosen as a preset.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from torch_demoopt.config import register_configs
    from torch_demoopt.config.schema import check_group_choices

    register_configs()
    bad = [o for o in overrides if not isinstance(o, str)]
    if bad:
        raise UserInputError(f"compose takes override strings like 'window.size=11'; got {bad}.")
    try:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            cfg = hydra_compose(config_name, overrides=list(overrides), return_hydra_config=True)
    except (HydraException, OmegaConfBaseException) as e:
        msg = " ".join(str(e).split())
        raise UserInputError(f"compose{tuple(overrides)}: {msg}") from None
    check_group_choices(dict(cfg.hydra.runtime.choices))
    with open_dict(cfg):
        del cfg["hydra"]
    OmegaConf.set_readonly(cfg, False)
    return cfg
