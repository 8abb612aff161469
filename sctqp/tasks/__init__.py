"""Tasks: what the arm is asked to do, as data and a few functions (:class:`Task`): the scene, the objects,
a placement sampler, the template, the success test and a time limit. Each subpackage declares its tasks
(``TASKS``) and :func:`get_task` finds them: :mod:`sctqp.tasks.pick` holds T1-T3.

Tasks sit below ``sim`` and ``study``: they read and write MuJoCo's model and data, never a condition, a user
or the study's grid.
"""

from sctqp.tasks.registry import get_task, task_names
from sctqp.tasks.task import MujocoScene, Task, TaskMonitor, TaskOutcome, TaskSetup, TemplateOptions

__all__ = [
    "MujocoScene",
    "Task",
    "TaskMonitor",
    "TaskOutcome",
    "TaskSetup",
    "TemplateOptions",
    "get_task",
    "task_names",
]
