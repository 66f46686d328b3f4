"""Obstacle geometry: analytic primitives, grid signed distance fields and scenes.

Supplies d_dist and epsilon_dist of the obstacle reward (seed eq. 3.2).
"""

from torch_demoopt.scene.grid_sdf import GridSDF
from torch_demoopt.scene.primitives import (
    FAR_DISTANCE,
    Box,
    Circle,
    Primitive,
    Sphere,
    primitive_from_dict,
    union_sdf,
)
from torch_demoopt.scene.scene import Scene
from torch_demoopt.scene.sdf_update import (
    BackgroundScanner,
    IncrementalPointCloudSDF,
    SDFUpdate,
    required_truncation,
)

__all__ = [
    "FAR_DISTANCE",
    "BackgroundScanner",
    "Box",
    "Circle",
    "GridSDF",
    "IncrementalPointCloudSDF",
    "Primitive",
    "SDFUpdate",
    "Scene",
    "Sphere",
    "primitive_from_dict",
    "required_truncation",
    "union_sdf",
]
