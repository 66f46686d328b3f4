"""The pick-and-place task (seed section 4.3): wrist trajectories on a table, 3-D task space.

A ball (6) and five boxes (1)-(5) on a table; nine demonstrations deliver the ball, three
each to boxes 1, 3 and 5 (none to 2 and 4). Wires one problem together from a config:

    demonstrations (synthetic, demos/pick_place.py, or a motion-capture csv / npz)
      -> demonstration distribution d (section 3.1.1)
      -> scene geometry -> grid distance field -> per-step obstacle reward (eq. 3.2)
      + the goals: drop points above the boxes, which the ProMP stage conditions on.

Scene geometry (``scene.source``): analytic primitives (``scene.obstacles``, settings A-D
in conf/scene/pick_place_{a,b,c,d}.yaml), a point cloud (scene/point_cloud.py) or a closed
triangle mesh (scene/mesh_sdf.py), all turned into a `GridSDF` over the grid box
``scene.grid_lower .. scene.grid_upper`` (or, when unset, the demonstrations and obstacles
with ``scene.grid_margin``), grown by ``scene.grid_padding`` on every side. Grids are cached
per scene within a process (`Scene.grid_sdf`, `point_cloud_sdf_from_file`,
`mesh_sdf_from_file`), so asking for the same scene twice builds it once.

Units are metres throughout. The optimiser itself is not called here.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor

from torch_demoopt.config.schema import (
    POINT_CLOUD_FILLS,
    SCENE_SOURCES,
    SceneConfig,
    TaskConfig,
)
from torch_demoopt.costs.obstacle import ObstacleReward
from torch_demoopt.demos import Demonstrations, load_demos
from torch_demoopt.demos.mocap import load_mocap
from torch_demoopt.demos.pick_place import (
    DEFAULT_BOXES,
    DEFAULT_START,
    pick_place_demos,
)
from torch_demoopt.distributions.fit import fit_trajectory_gaussian
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import GridSDF, Scene
from torch_demoopt.scene.scene import check_start_and_goal
from torch_demoopt.tasks.letter import (
    DEFAULT_GRID_RESOLUTION,
    resolve_device,
    resolve_dtype,
)

__all__ = ["PickPlaceProblem", "build_pick_place_problem", "build_scene", "grid_bounds"]

_SCENES: OrderedDict[tuple, Scene] = OrderedDict()  # primitive scenes built in this process
_SCENE_CACHE_SIZE = 8


class PickPlaceProblem(NamedTuple):
    """What `build_pick_place_problem` returns (the first five fields as `LetterProblem`).

    demos: time-normalised demonstrations, positions (K, T, 3) [m].
    demo_dist: d, mean (T, 3), covariance (T*3, T*3).
    scene: the primitive obstacles (empty for point-cloud and mesh scenes: their geometry
        lives only in `sdf`).
    reward_fn: (N, T, 3) positions -> (N, T) per-step rewards (eq. 3.2, scaled; <= 0).
    sdf: the grid distance field, (..., 3) -> (...) [m].
    goals: (B, 3) drop points above boxes 1..B [m].
    goal_names: B labels, ``"box_1" .. "box_B"``.
    """

    demos: Demonstrations
    demo_dist: TrajectoryGaussian
    scene: Scene
    reward_fn: Callable[[Tensor], Tensor]
    sdf: GridSDF
    goals: Tensor
    goal_names: list[str]


def _vector3(value, what: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise UserInputError(f"{what} must be three numbers [x, y, z], got {value!r}.") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise UserInputError(f"{what} must be three finite numbers [x, y, z], got {value!r}.")
    return v


def grid_bounds(sc: SceneConfig, points: Tensor, scene: Scene | None) -> tuple[list, list]:
    """Grid box of a scene config: explicit corners, or demos (+ obstacles) with a margin.

    Args:
        sc: scene config (grid_lower, grid_upper, grid_margin, grid_padding).
        points: (..., 3) points the grid must cover when no corners are given [m].
        scene: primitive obstacles to cover as well (None or empty: only the points).

    Returns:
        lower, upper: 3 floats each [m], grown by grid_padding.
    """
    if (sc.grid_lower is None) != (sc.grid_upper is None):
        raise UserInputError("set both scene.grid_lower and scene.grid_upper, or neither.")
    pad = float(sc.grid_padding)
    if not (math.isfinite(pad) and pad >= 0):
        raise UserInputError(f"scene.grid_padding={sc.grid_padding} must be >= 0 [m].")
    if sc.grid_lower is not None:
        lo = _vector3(sc.grid_lower, "scene.grid_lower")
        hi = _vector3(sc.grid_upper, "scene.grid_upper")
        if any(h <= l for l, h in zip(lo, hi, strict=True)):
            raise UserInputError(
                f"scene.grid_lower={list(lo)} must be below scene.grid_upper={list(hi)} on "
                "every axis."
            )
    else:
        if not (sc.grid_margin >= 0):
            raise UserInputError(f"scene.grid_margin={sc.grid_margin} must be >= 0.")
        cover = scene if scene is not None else Scene([], 3, 1.0)
        lo_t, hi_t = cover.bounds_around(points, 0.0)
        margin = float(sc.grid_margin * (hi_t - lo_t).max())
        lo_t, hi_t = cover.bounds_around(points, margin)
        lo, hi = lo_t.tolist(), hi_t.tolist()
    return [v - pad for v in lo], [v + pad for v in hi]


def build_scene(
    sc: SceneConfig, points: Tensor, dtype: torch.dtype, device: torch.device
) -> tuple[Scene, GridSDF]:
    """Scene and grid distance field of a 3-D scene config (any ``scene.source``).

    Args:
        sc: the scene config.
        points: (..., 3) points the grid must cover if its corners are not set [m].
        dtype, device: of the grid.

    Returns:
        (scene, sdf): the primitive obstacles (empty for files) and the GridSDF.
    """
    if sc.source not in SCENE_SOURCES:
        raise UserInputError(
            f"scene.source={sc.source!r} is unknown; choose one of {list(SCENE_SOURCES)}."
        )
    resolution = sc.grid_resolution
    if resolution is None:  # null: the default; 0 is an error of grid_sdf
        resolution = DEFAULT_GRID_RESOLUTION[3]
    if sc.source == "primitives":
        if sc.path:
            raise UserInputError(
                f"scene.path={sc.path!r} is set but scene.source=primitives; use "
                "scene=from_point_cloud or scene=from_mesh to read a file."
            )
        scene = Scene.from_config(list(sc.obstacles), 3, sc.safety_radius)
        # reuse an equal scene so that its grid cache (Scene.grid_sdf) serves repeated builds
        key = (scene.obstacles, scene.safety_radius)
        scene = _SCENES.setdefault(key, scene)
        _SCENES.move_to_end(key)
        while len(_SCENES) > _SCENE_CACHE_SIZE:
            _SCENES.popitem(last=False)
        lo, hi = grid_bounds(sc, points, scene)
        return scene, scene.grid_sdf(lo, hi, resolution, dtype=dtype, device=device)

    if not sc.path:
        raise UserInputError(
            f"scene.source={sc.source} needs a file: set scene.path=<file> (e.g. "
            f"scene.path={'my_mesh.stl' if sc.source == 'mesh' else 'my_scan.ply'})."
        )
    if list(sc.obstacles):
        raise UserInputError(
            f"scene.source={sc.source} reads the geometry from scene.path; scene.obstacles must "
            "be empty (scene.obstacles=[])."
        )
    scene = Scene([], 3, sc.safety_radius)
    lo, hi = grid_bounds(sc, points, None)
    path = os.path.expanduser(sc.path)
    if sc.source == "point_cloud":
        from torch_demoopt.scene.point_cloud import point_cloud_sdf_from_file

        if sc.fill not in POINT_CLOUD_FILLS:
            raise UserInputError(
                f"scene.fill={sc.fill!r} is unknown; choose one of {list(POINT_CLOUD_FILLS)}."
            )
        sdf = point_cloud_sdf_from_file(
            path, lo, hi, resolution, scale=sc.scale, fill=sc.fill, dtype=dtype, device=device
        )
    else:
        from torch_demoopt.scene.mesh_sdf import mesh_sdf_from_file

        sdf = mesh_sdf_from_file(
            path, lo, hi, resolution, scale=sc.scale, dtype=dtype, device=device
        )
    return scene, sdf


def _load_demos(task: TaskConfig) -> Demonstrations:
    start = _vector3(task.start or DEFAULT_START, "task.start")
    boxes = [_vector3(b, f"task.boxes[{i}]") for i, b in enumerate(task.boxes or DEFAULT_BOXES)]
    if task.demos:
        p = str(task.demos)
        if p.lower().endswith(".csv") or os.path.isdir(p) or any(ch in p for ch in "*?["):
            return load_mocap(p, task.points, marker=task.marker, rate=task.rate, scale=task.scale)
        demos = load_demos(p, task.points, units="m")
        if task.scale != 1.0:
            demos = Demonstrations(
                demos.positions * task.scale, demos.names, demos.dof_names, "m", demos.source
            )
        return demos
    g = torch.Generator().manual_seed(int(task.demo_seed))
    return pick_place_demos(
        g,
        task.points,
        start=start,
        boxes=boxes,
        demo_boxes=list(task.demo_boxes) or [1, 3, 5],
        per_box=task.demos_per_box,
        rate=task.rate,
    )


def build_pick_place_problem(
    task: TaskConfig, scene: SceneConfig, dtype: str = "float64", device: str = "cpu"
) -> PickPlaceProblem:
    """Build demonstrations, d, scene, reward, distance field and goals (``task=pick_place``).

    Args:
        task: read: demos, points, start, boxes, demo_boxes, demos_per_box, demo_seed, rate,
            marker, scale, regularization.
        scene: primitives or a mesh / point-cloud file, safety radius, weight, grid.
        dtype: ``"float64"`` or ``"float32"``.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.

    Returns:
        `PickPlaceProblem`, all tensors in `dtype` on `device`.

    Raises:
        UserInputError: bad demo file, demos not 3-D, bad boxes, bad scene (obstacles,
            file, grid), unsupported dtype or device.
    """
    dtype, device = resolve_dtype(dtype), resolve_device(device)
    demos = _load_demos(task)
    if demos.D != 3:
        raise UserInputError(
            f"{demos.source}: the pick_place task needs x, y, z positions, but the "
            f"demonstrations have D = {demos.D} degrees of freedom."
        )
    demos = demos.to(dtype=dtype, device=device)
    demo_dist = fit_trajectory_gaussian(demos.positions, task.regularization)
    boxes = [_vector3(b, f"task.boxes[{i}]") for i, b in enumerate(task.boxes or DEFAULT_BOXES)]
    goals = torch.tensor(boxes, dtype=dtype, device=device)  # (B, 3)
    sc = scene
    scene, sdf = build_scene(sc, demos.positions, dtype, device)
    check_start_and_goal(sdf, demos.positions, "m")
    reward_fn = ObstacleReward(sdf, sc.safety_radius, sc.obstacle_weight)
    names = [f"box_{i + 1}" for i in range(len(boxes))]
    return PickPlaceProblem(demos, demo_dist, scene, reward_fn, sdf, goals, names)
