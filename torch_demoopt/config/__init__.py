"""Structured-config schema (Hydra ConfigStore) of the experiments; see schema.py."""

from torch_demoopt.config.schema import (
    DEVICES,
    DTYPES,
    Config,
    LoggerConfig,
    SceneConfig,
    TaskConfig,
    register_configs,
)

__all__ = [
    "DEVICES",
    "DTYPES",
    "Config",
    "LoggerConfig",
    "SceneConfig",
    "TaskConfig",
    "register_configs",
]
