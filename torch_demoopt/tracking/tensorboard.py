"""TensorBoard logging of a run: per-iteration scalars, figures, hparams with final metrics.

Tags follow ``<group>/<metric>`` (``reward/mean``, ``kl/demos``, ``reps/eta``,
``cost/obstacle``, ``reps/ess``, ...). The final metrics go to the hparams plugin under
``metrics/<key>`` (distinct from the per-iteration tags, as the plugin requires), written
with ``run_name="."`` into the same directory, so one run directory (one sweep job) is one
TensorBoard run.

Figures: `log_figure` takes a matplotlib Figure (``add_figure``); the entry points instead
draw each figure once (`viz.render_figures`) and give the same pixels to the PNG file and
to `log_image`, because ``add_figure`` draws the figure again (measured on the default job:
about 0.5 s of the 3 s its six figures took).

The `SummaryWriter` is created on the first write, so a run that fails before logging
anything leaves no empty events file behind; ``enabled=False`` turns every call into a
no-op.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["TensorBoardLogger", "flatten_hparams"]


def flatten_hparams(config: Mapping, prefix: str = "") -> dict:
    """Nested config -> flat ``{"optimizer.B": 1.0, ...}`` of TensorBoard hparam types.

    Lists (e.g. scene.obstacles) become their JSON text; None becomes "null".
    """
    out: dict = {}
    for k, v in config.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_hparams(v, key + "."))
        elif isinstance(v, (bool, int, float, str)):
            out[key] = v
        elif v is None:
            out[key] = "null"
        else:
            out[key] = json.dumps(v, default=str)
    return out


class TensorBoardLogger:
    """Small wrapper around `torch.utils.tensorboard.SummaryWriter`.

    Args:
        log_dir: directory of the events files (the run directory); None: no logging.
        enabled: False makes every method a no-op.
    """

    def __init__(self, log_dir: str | os.PathLike | None, enabled: bool = True):
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.enabled = bool(enabled) and log_dir is not None
        self._writer = None

    @property
    def writer(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.log_dir))
        return self._writer

    def log_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        """One value per tag at `step`; non-finite values are skipped."""
        if not self.enabled:
            return
        for tag, value in scalars.items():
            v = float(value)
            if math.isfinite(v):
                self.writer.add_scalar(tag, v, global_step=step)

    def log_figure(self, tag: str, figure, step: int | None = None) -> None:
        """A matplotlib Figure as an image (the figure stays open for saving)."""
        if not self.enabled:
            return
        self.writer.add_figure(tag, figure, global_step=step, close=False)

    def log_image(self, tag: str, rgba, step: int | None = None) -> None:
        """An (H, W, 4) uint8 image, e.g. from `viz.render_figures` (alpha dropped)."""
        if not self.enabled:
            return
        self.writer.add_image(tag, rgba[..., :3], global_step=step, dataformats="HWC")

    def log_hparams(self, hparams: Mapping, metrics: Mapping) -> None:
        """Hparams (flattened) with the final metrics; numeric finite metrics only.

        Args:
            hparams: nested or flat config values.
            metrics: metric name -> value; bools count as 0/1, None/str/non-finite dropped.
        """
        if not self.enabled:
            return
        flat = flatten_hparams(hparams)
        values = {}
        for k, v in metrics.items():
            if isinstance(v, bool):
                v = float(v)
            if isinstance(v, (int, float)) and math.isfinite(v):
                values[f"metrics/{k}"] = float(v)
        self.writer.add_hparams(flat, values, run_name=".")

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> TensorBoardLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
