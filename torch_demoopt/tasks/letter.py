"""The letter task (seed section 3.3): redraw handwritten demonstrations around obstacles.

Wires the pieces of one problem together from a config: demonstrations (a LASA shape or a
user file) -> demonstration distribution d (section 3.1.1) -> scene and grid distance
field -> per-step obstacle reward (eq. 3.2). The optimiser itself is not called here.

Everything lives in task space: the demos are positions of dimension D = 2 or 3 and the
obstacles are given in the same units and axes.

Besides files and LASA shapes, ``task.demos`` may name one of the thesis' toy sets
(section 3.2), ``synthetic:smooth_1d`` or ``synthetic:half_smooth_half_rough`` (optionally
``:<K>`` demos, default 10), drawn with ``task.demo_seed``: 1-D curves lifted to the
(phase, y) plane of the thesis' figures, so that obstacles are discs or boxes there
(torch_demoopt/demos/toy.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch

from torch_demoopt.config.schema import DEVICES, DTYPES, Config, SceneConfig, TaskConfig
from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.demos import Demonstrations, load_demos, load_lasa
from torch_demoopt.demos.toy import is_toy_source, load_toy
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import GridSDF, Scene
from torch_demoopt.scene.scene import check_start_and_goal, place_on_demo_mean

__all__ = ["DEFAULT_GRID_RESOLUTION", "LetterProblem", "build_letter_problem", "resolve_device"]

# grid points per axis when scene.grid_resolution is null: 256^2 is ~0.2 mm on a LASA letter;
# 96^3 keeps a 3-D float64 grid at 7 MB
DEFAULT_GRID_RESOLUTION = {2: 256, 3: 96}


class LetterProblem(NamedTuple):
    """What `build_letter_problem` returns (unpacks as a 5-tuple).

    demos: the time-normalised demonstrations, positions (K, T, D) [demo units].
    demo_dist: d, mean (T, D), covariance (T*D, T*D).
    scene: the obstacles.
    reward_fn: (N, T, D) positions -> (N, T) per-step rewards (eq. 3.2, scaled; <= 0).
    sdf: the grid distance field the reward reads, (..., D) -> (...) [demo units].
    """

    demos: Demonstrations
    demo_dist: TrajectoryGaussian
    scene: Scene
    reward_fn: Callable[[torch.Tensor], torch.Tensor]
    sdf: GridSDF


def resolve_dtype(name: str) -> torch.dtype:
    """ "float64" | "float32" -> torch dtype."""
    if name not in DTYPES:
        raise UserInputError(f"dtype={name!r} is not supported; choose one of {list(DTYPES)}.")
    return getattr(torch, name)


def resolve_device(name: str) -> torch.device:
    """ "cpu" | "cuda" | "auto" (cuda if available) -> torch device."""
    if name not in DEVICES:
        raise UserInputError(f"device={name!r} is not supported; choose one of {list(DEVICES)}.")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise UserInputError("device=cuda but no CUDA device is available; use device=cpu.")
    return torch.device(name)


def _as_config(cfg) -> Config:
    # the library takes dataclasses: turn a composed DictConfig into the schema objects
    if isinstance(cfg, Config):
        return cfg
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return OmegaConf.to_object(cfg)
    raise TypeError(f"expected a Config or a composed DictConfig, got {type(cfg).__name__}")


def build_letter_problem(
    task: TaskConfig, scene: SceneConfig, dtype: str = "float64", device: str = "cpu"
) -> LetterProblem:
    """Build demonstrations, d, scene, reward and distance field (``task=letter``).

    Args:
        task: read: shape, demos, points, demo_seed (toy sets), regularization.
        scene: the obstacles (primitives), safety radius, reward weight, grid settings.
        dtype: ``"float64"`` or ``"float32"``.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.

    Returns:
        `LetterProblem` (demos, demo_dist, scene, reward_fn, sdf), all in `dtype` on
        `device`.

    Raises:
        UserInputError: unknown shape, bad demo file or toy set, demos not 2-D/3-D, bad obstacles,
            bad safety radius / weight / grid settings, unsupported dtype or device.
    """
    dtype, device = resolve_dtype(dtype), resolve_device(device)
    sc = scene

    if is_toy_source(task.demos):
        demos = load_toy(task.demos, task.points, task.demo_seed)
    elif task.demos:
        demos = load_demos(task.demos, task.points)
    else:
        demos = load_lasa(task.shape, task.points)
    if demos.D not in (2, 3):
        raise UserInputError(
            f"{demos.source}: the letter task works in task space and needs 2-D or 3-D "
            f"positions, but the demonstrations have D = {demos.D} degrees of freedom."
        )
    demos = demos.to(dtype=dtype, device=device)
    demo_dist = fit_trajectory_gaussian(demos.positions, task.regularization)

    if sc.source != "primitives" or sc.path:
        # the letter task builds its field from `scene.obstacles` only; reading the file
        # silently as nothing would run the task without the obstacle the user gave
        raise UserInputError(
            f"scene.source={sc.source!r} (scene.path={sc.path!r}): the letter task takes "
            "its obstacles as primitives (scene.obstacles) only; meshes and point clouds "
            "are read by task=pick_place."
        )
    obstacles = place_on_demo_mean(sc.obstacles, demos.positions.mean(0))
    scene = Scene.from_config(obstacles, demos.D, sc.safety_radius)
    if not (sc.grid_margin >= 0):
        raise UserInputError(
            f"scene.grid_margin={sc.grid_margin} must be >= 0 (a fraction of the bounding box)."
        )
    lower, upper = scene.bounds_around(demos.positions, 0.0)
    margin = float(sc.grid_margin * (upper - lower).max())
    lower, upper = scene.bounds_around(demos.positions, margin)
    bounds = zip("xyz"[: demos.D], lower.tolist(), upper.tolist(), strict=True)
    flat = [axis for axis, lo, hi in bounds if not lo < hi]
    if flat:  # else GridSDF refuses the box, without saying why it is empty
        why = (
            "no demonstration moves and no obstacle is given: check the file's columns"
            if margin == 0 and sc.grid_margin > 0
            else "set scene.grid_margin > 0"
        )
        raise UserInputError(
            f"{demos.source}: the demonstrations and obstacles span nothing along "
            f"{', '.join(flat)}, so the distance grid has no box ({why})."
        )
    resolution = sc.grid_resolution
    if resolution is None:
        resolution = DEFAULT_GRID_RESOLUTION[demos.D]
    sdf = scene.grid_sdf(lower, upper, resolution, dtype=dtype, device=device)
    check_start_and_goal(sdf, demos.positions, demos.units)
    reward_fn = ObstacleReward(sdf, sc.safety_radius, sc.obstacle_weight)
    return LetterProblem(demos, demo_dist, scene, reward_fn, sdf)
