"""A synthetic depth camera: the point cloud a Kinect-like sensor would see of a scene.

The seed obtains its distance field from a Kinect point cloud of the table (section
4.3.1, Fig. 4.9). To run that path -- depth camera -> point cloud -> distance field ->
optimisation -- without the hardware, this module renders a depth image of analytic
primitives (`Box`, `Sphere`) by ray casting and back-projects it to a point cloud:

* **Camera**: pinhole, ``width x height`` pixels, vertical field of view ``fov_y``, at
  ``position`` looking at ``target`` with ``up`` defining the image's up direction (world
  frame, metres). Rays through the pixel centres; the first surface hit along each ray is
  kept (occlusion), rays that hit nothing or beyond ``max_range`` give no point.
* **Noise**: each depth (distance along the optical axis, as a depth camera reports it) is
  perturbed by N(0, (noise_a + noise_b * depth^2)^2), the quadratic growth of structured-light
  sensors' depth noise with distance (defaults: 0.5 mm + 1.5 mm/m^2).

`synthetic_scan` returns (P, 3) world points; save them with
`scene.point_cloud.save_point_cloud` and read them back with ``scene.source=point_cloud``.
From the shell (writes the cloud of a scene preset's obstacles)::

    python experiments/depth_scan.py conf/scene/pick_place_d.yaml scan_d.ply
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene.primitives import Box, Primitive, Sphere

__all__ = ["DEFAULT_CAMERA", "PinholeCamera", "cast_rays", "render_depth", "synthetic_scan"]


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole depth camera.

    position: (3,) optical centre [m], world frame.
    target: (3,) point the optical axis passes through [m].
    up: (3,) world direction that appears upwards in the image.
    width, height: image size [pixels].
    fov_y: vertical field of view [deg].
    max_range: farthest measurable depth [m].
    noise_a, noise_b: depth noise std = noise_a + noise_b * depth^2 [m, 1/m].
    """

    position: tuple[float, float, float] = (0.0, -0.35, 1.60)
    target: tuple[float, float, float] = (0.0, 0.28, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    width: int = 640
    height: int = 480
    fov_y: float = 45.0
    max_range: float = 4.0
    noise_a: float = 0.0005
    noise_b: float = 0.0015

    def __post_init__(self):
        for name in ("position", "target", "up"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise UserInputError(f"camera {name} must be 3 finite numbers, got {v}.")
            object.__setattr__(self, name, v)
        if (
            not (isinstance(self.width, int) and isinstance(self.height, int))
            or min(self.width, self.height) < 1
        ):
            raise UserInputError(
                f"camera image size must be positive ints, got {self.width}x{self.height}."
            )
        if not 0.0 < self.fov_y < 180.0:
            raise UserInputError(f"camera fov_y={self.fov_y} must be in (0, 180) degrees.")
        if not (self.max_range > 0 and self.noise_a >= 0 and self.noise_b >= 0):
            raise UserInputError("camera max_range must be > 0 and noise_a, noise_b >= 0.")

    def frame(self, dtype=torch.float64, device=None) -> tuple[Tensor, Tensor]:
        """(3,) optical centre and (3, 3) rotation R_world_cam; camera axes: x right,
        y down, z forward (the optical axis)."""
        c = torch.tensor(self.position, dtype=dtype, device=device)
        fwd = torch.tensor(self.target, dtype=dtype, device=device) - c
        if float(fwd.norm()) == 0.0:
            raise UserInputError("camera target must differ from its position.")
        fwd = fwd / fwd.norm()
        up = torch.tensor(self.up, dtype=dtype, device=device)
        right = torch.linalg.cross(fwd, up)
        if float(right.norm()) < 1e-9:
            raise UserInputError("camera up must not be parallel to the viewing direction.")
        right = right / right.norm()
        down = torch.linalg.cross(fwd, right)
        return c, torch.stack([right, down, fwd], dim=1)

    def rays(self, dtype=torch.float64, device=None) -> tuple[Tensor, Tensor, Tensor]:
        """Rays through the pixel centres: origin (3,), unit directions (H*W, 3) in the world
        frame, and the cosine of each ray with the optical axis (H*W,)."""
        c, R = self.frame(dtype, device)
        f = 0.5 * self.height / math.tan(math.radians(self.fov_y) / 2)  # focal length [px]
        u = torch.arange(self.width, dtype=dtype, device=device) + 0.5 - self.width / 2
        v = torch.arange(self.height, dtype=dtype, device=device) + 0.5 - self.height / 2
        vv, uu = torch.meshgrid(v, u, indexing="ij")  # (H, W)
        d_cam = torch.stack([uu / f, vv / f, torch.ones_like(uu)], dim=-1).reshape(-1, 3)
        cos = 1.0 / d_cam.norm(dim=-1)
        return c, (d_cam * cos[:, None]) @ R.T, cos


DEFAULT_CAMERA = PinholeCamera()


def _ray_box(origin: Tensor, dirs: Tensor, box: Box) -> Tensor:
    """Distance along each ray to the first hit of an axis-aligned box (inf if none)."""
    lo, hi = (torch.tensor(b, dtype=dirs.dtype, device=dirs.device) for b in box.bounds())
    with torch.no_grad():
        inv = 1.0 / torch.where(dirs == 0, torch.full_like(dirs, 1e-300), dirs)
        t1, t2 = (lo - origin) * inv, (hi - origin) * inv  # (R, 3) slab crossings
        t_near = torch.minimum(t1, t2).amax(-1)
        t_far = torch.maximum(t1, t2).amin(-1)
    hit = (t_near <= t_far) & (t_far > 0)
    t = torch.where(t_near > 0, t_near, t_far)  # a camera inside the box sees its inside
    return torch.where(hit, t, torch.full_like(t, math.inf))


def _ray_sphere(origin: Tensor, dirs: Tensor, sphere: Sphere) -> Tensor:
    c = torch.tensor(sphere.center, dtype=dirs.dtype, device=dirs.device)
    oc = origin - c
    b = dirs @ oc  # (R,)
    disc = b * b - (oc @ oc - sphere.radius**2)
    sq = disc.clamp_min(0).sqrt()
    t0, t1 = -b - sq, -b + sq
    t = torch.where(t0 > 0, t0, t1)
    return torch.where((disc >= 0) & (t > 0), t, torch.full_like(t, math.inf))


def cast_rays(origin: Tensor, dirs: Tensor, primitives: Sequence[Primitive]) -> Tensor:
    """Distance along each ray to the nearest primitive surface.

    Args:
        origin: (3,) ray origin [m].
        dirs: (R, 3) unit directions.
        primitives: 3-D `Box` / `Sphere` obstacles.

    Returns:
        (R,) distance [m], inf where a ray hits nothing.
    """
    t = torch.full(dirs.shape[:1], math.inf, dtype=dirs.dtype, device=dirs.device)
    for i, p in enumerate(primitives):
        if p.dim != 3:
            raise UserInputError(
                f"obstacle {i} is {p.dim}-D; the depth camera needs 3-D primitives."
            )
        hit = _ray_box(origin, dirs, p) if isinstance(p, Box) else _ray_sphere(origin, dirs, p)
        t = torch.minimum(t, hit)
    return t


def render_depth(
    primitives: Sequence[Primitive],
    camera: PinholeCamera = DEFAULT_CAMERA,
    dtype=torch.float64,
    device=None,
) -> Tensor:
    """Noise-free depth image (H, W) [m] along the optical axis; inf where nothing is seen."""
    c, dirs, cos = camera.rays(dtype, device)
    depth = cast_rays(c, dirs, primitives) * cos
    depth = torch.where(depth <= camera.max_range, depth, torch.full_like(depth, math.inf))
    return depth.reshape(camera.height, camera.width)


def synthetic_scan(
    primitives: Sequence[Primitive],
    camera: PinholeCamera = DEFAULT_CAMERA,
    generator: torch.Generator | None = None,
    *,
    dtype: torch.dtype = torch.float64,
    device=None,
) -> Tensor:
    """Point cloud of the scene as the camera sees it, with depth noise.

    Args:
        primitives: the scene's 3-D obstacles (include the table if it should be seen).
        camera: the depth camera.
        generator: randomness of the depth noise (None: no noise).
        dtype, device: of the returned points.

    Returns:
        (P, 3) world points [m], one per pixel that sees a surface, row-major pixel order.
    """
    c, dirs, cos = camera.rays(dtype, device)
    depth = cast_rays(c, dirs, primitives) * cos  # (R,) along the optical axis
    seen = torch.isfinite(depth) & (depth <= camera.max_range)
    depth, dirs, cos = depth[seen], dirs[seen], cos[seen]
    if generator is not None:
        std = camera.noise_a + camera.noise_b * depth**2
        depth = depth + std * torch.randn(
            depth.shape, generator=generator, dtype=dtype, device=generator.device
        ).to(device=depth.device)
    return c + dirs * (depth / cos)[:, None]
