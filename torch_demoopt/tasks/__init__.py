"""Tasks: build a problem (demos, d, scene, reward, distance field) from a config.

`TASKS` maps ``task.name`` to its builder; the experiment scripts dispatch through it.
A problem may also carry ``goals`` (B, D): then the experiment runs the ProMP stage
(torch_demoopt/promp/pipeline.py) and conditions on the goals ``promp.condition_on``.

A robot under any of these problems (``robot.*``, ``space=joint``): `build_robot`
(tasks/robot_setup.py: chain, spheres, base pose), `build_joint_task` (tasks/joint.py: IK
of the demos, whole-arm reward) on the joint-space problem of tasks/joint_problem.py
(normalisation, the reward of every collision sphere, task space -> IK), and the ProMP
stage in joint space (tasks/joint_promp.py).
"""

from torch_demoopt.tasks.joint import JointTask, build_joint_task
from torch_demoopt.tasks.letter import LetterProblem, build_letter_problem
from torch_demoopt.tasks.pick_place import PickPlaceProblem, build_pick_place_problem
from torch_demoopt.tasks.robot_setup import RobotSetup, build_robot

TASKS = {"letter": build_letter_problem, "pick_place": build_pick_place_problem}

__all__ = [
    "TASKS",
    "JointTask",
    "LetterProblem",
    "PickPlaceProblem",
    "RobotSetup",
    "build_joint_task",
    "build_letter_problem",
    "build_pick_place_problem",
    "build_robot",
]
