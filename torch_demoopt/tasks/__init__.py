"""Tasks: build a problem (demos, d, scene, reward, distance field) from a config.

`TASKS` maps ``task.name`` to its builder; the experiment scripts dispatch through it.
"""

from torch_demoopt.tasks.letter import LetterProblem, build_letter_problem

TASKS = {"letter": build_letter_problem}

__all__ = ["TASKS", "LetterProblem", "build_letter_problem"]
