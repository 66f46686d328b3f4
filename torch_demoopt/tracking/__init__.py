"""Experiment tracking (TensorBoard); see tensorboard.py."""

from torch_demoopt.tracking.tensorboard import TensorBoardLogger, flatten_hparams

__all__ = ["TensorBoardLogger", "flatten_hparams"]
