"""Robot models: the planar two-link arm of the toy example and URDF serial chains (KUKA).

`Planar2Link` is pure torch. `KinematicChain` reads a URDF (the KUKA LBR iiwa 14 ships as
`IIWA14_URDF`) and evaluates FK with its own float64-parsed kernel `ChainFK`.
"""

from torch_demoopt.robots.chain import IIWA14_URDF, ChainFK, JointSpec, KinematicChain
from torch_demoopt.robots.planar import Planar2Link

__all__ = ["IIWA14_URDF", "ChainFK", "JointSpec", "KinematicChain", "Planar2Link"]
