"""Rewards built from a scene (and a robot): per-time-step rewards the optimiser sums."""

from torch_demoopt.costs.obstacle import ObstacleReward, collision_free

__all__ = ["ObstacleReward", "collision_free"]
