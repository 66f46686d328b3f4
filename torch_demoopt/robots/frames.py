"""Where the robot stands: its base pose in the world, and its end effector.

`BaseFrame` maps between the world frame (scene, demonstrations) and the robot's base
frame, p_world = R p_base + t, and turns a world distance field into one of base-frame
points (the collision spheres live in the base frame); `end_effector_positions` is the
forward kinematics of the end effector for either robot model. No equation of the seed:
it places its robots without saying how (the choices are in conf/robot/*.yaml).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots.planar import Planar2Link

__all__ = ["BaseFrame", "end_effector_positions"]

SDF = Callable[[Tensor], Tensor]


def end_effector_positions(robot, q: Tensor) -> Tensor:
    """End-effector positions of joint values.

    Args:
        robot: `KinematicChain` or `Planar2Link`.
        q: (..., D) joint angles [rad].

    Returns:
        (..., 3) ((..., 2) planar) positions [m] in the base frame.
    """
    if isinstance(robot, Planar2Link):
        return robot.fk(q)
    return robot.ee_position(q)


# --------------------------------------------------------------------------- base frame


@dataclass(eq=False)
class BaseFrame:
    """Pose of the robot base in the world (scene and demo) frame: p_world = R p_base + t.

    rotation: (dim, dim) R_world_base.
    translation: (dim,) t_world_base [m].
    """

    rotation: Tensor
    translation: Tensor

    @classmethod
    def make(cls, base, dim: int, dtype=torch.float64, device=None) -> BaseFrame:
        """From None (identity), a (dim,) base position [m], a (dim+1, dim+1) homogeneous
        T_world_base, or a BaseFrame."""
        if isinstance(base, BaseFrame):
            return base
        eye = torch.eye(dim, dtype=dtype, device=device)
        if base is None:
            return cls(eye, torch.zeros(dim, dtype=dtype, device=device))
        b = torch.as_tensor(base, dtype=dtype, device=device)
        if b.shape == (dim,):
            return cls(eye, b)
        if b.shape == (dim + 1, dim + 1):
            R = b[:dim, :dim]
            if not torch.allclose(R @ R.T, eye, atol=1e-6) or float(torch.det(R)) <= 0:
                raise UserInputError(f"base pose: the rotation block is not a rotation: {R}.")
            return cls(R, b[:dim, dim])
        raise UserInputError(
            f"base must be a ({dim},) position [m] or a ({dim + 1}, {dim + 1}) homogeneous "
            f"pose T_world_base, got shape {tuple(b.shape)}."
        )

    def to_world(self, p: Tensor) -> Tensor:
        """(..., dim) base-frame points -> world points [m]."""
        dim = p.shape[-1]  # one fused multiply-add over the flattened points: ~2x matmul
        flat = torch.addmm(self.translation.to(p), p.reshape(-1, dim), self.rotation.to(p).T)
        return flat.reshape(p.shape)

    def to_base(self, p: Tensor) -> Tensor:
        """(..., dim) world points -> base-frame points [m]."""
        return (p - self.translation.to(p)) @ self.rotation.to(p)

    def rotation_to_base(self, R: Tensor) -> Tensor:
        """(..., 3, 3) R_world_x -> R_base_x."""
        return self.rotation.to(R).T @ R

    def sdf_in_base(self, sdf: SDF) -> SDF:
        """A distance field of world points as one of base-frame points."""
        return _SDFInBase(sdf, self)


class _SDFInBase:
    def __init__(self, sdf: SDF, base: BaseFrame) -> None:
        self.sdf, self.base = sdf, base

    def __call__(self, points: Tensor) -> Tensor:
        return self.sdf(self.base.to_world(points))

    def __repr__(self) -> str:
        return f"SDFInBase({self.sdf!r})"
