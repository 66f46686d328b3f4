"""Tasks: build a problem (demos, d, scene, reward, distance field) from a config.

`TASKS` maps ``task.name`` to its builder, which takes the task and scene settings
(``builder(task, scene, dtype, device)``); `build_problem(cfg)` dispatches a run's config.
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

#: task.name -> builder(task, scene, dtype, device)
TASKS = {"letter": build_letter_problem, "pick_place": build_pick_place_problem}


def build_problem(cfg):
    """The problem of a run's config: ``TASKS[cfg.task.name](cfg.task, cfg.scene, cfg.dtype,
    cfg.device)``.

    Args:
        cfg: a `torch_demoopt.config.Config` (or the DictConfig composed from it).
    Raises:
        UserInputError: an unknown task name, or what the builder raises.
    """
    from torch_demoopt.errors import UserInputError
    from torch_demoopt.tasks.letter import _as_config

    cfg = _as_config(cfg)
    if cfg.task.name not in TASKS:
        raise UserInputError(
            f"task.name={cfg.task.name!r} is unknown; choose one of {list(TASKS)}."
        )
    return TASKS[cfg.task.name](cfg.task, cfg.scene, cfg.dtype, cfg.device)


__all__ = [
    "TASKS",
    "JointTask",
    "LetterProblem",
    "PickPlaceProblem",
    "RobotSetup",
    "build_joint_task",
    "build_letter_problem",
    "build_pick_place_problem",
    "build_problem",
    "build_robot",
]
