"""Rewards built from a scene (and a robot): per-time-step rewards the optimiser sums.

obstacle.py        end-effector / point obstacle reward, seed eq. 3.2
robot_obstacle.py  the same for every collision sphere of a robot arm (whole-arm collision)
joint_limits.py    clipping rollouts to joint limits, limit-proximity reward, limit rate
"""

from torch_demoopt.costs.joint_limits import JointLimitReward, clip_to_limits, joint_limit_rate
from torch_demoopt.costs.obstacle import ObstacleReward, collision_free
from torch_demoopt.costs.robot_obstacle import RobotObstacleReward, robot_collision_free

__all__ = [
    "JointLimitReward",
    "ObstacleReward",
    "RobotObstacleReward",
    "clip_to_limits",
    "collision_free",
    "joint_limit_rate",
    "robot_collision_free",
]
