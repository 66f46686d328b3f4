"""An obstacle over the demos' start or goal is the user's mistake, reported clearly."""

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import Scene
from torch_demoopt.scene.scene import check_start_and_goal


def demos():
    t = torch.linspace(0, 1, 10, dtype=torch.float64)
    line = torch.stack([t, torch.zeros_like(t)], -1)
    return torch.stack([line, line + torch.tensor([0.0, 0.1], dtype=torch.float64)])  # (2, 10, 2)


@pytest.mark.parametrize("center,where", [([0.0, 0.0], "start"), ([1.0, 0.1], "end")])
def test_covered_start_or_goal_raises(center, where):
    scene = Scene.from_config([{"kind": "circle", "center": center, "radius": 0.05}], 2, 0.01)
    with pytest.raises(UserInputError, match=where):
        check_start_and_goal(scene.analytic_sdf, demos())


def test_obstacle_in_the_middle_is_fine():
    scene = Scene.from_config([{"kind": "circle", "center": [0.5, 0.0], "radius": 0.05}], 2, 0.01)
    check_start_and_goal(scene.analytic_sdf, demos())
    check_start_and_goal(Scene([], 2, 0.01).analytic_sdf, demos())
