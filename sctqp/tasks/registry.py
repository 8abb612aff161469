"""The tasks sctqp knows, by name: every subpackage of :mod:`sctqp.tasks` that declares ``TASKS`` (a tuple of
:class:`~sctqp.tasks.task.Task`) is found here, so a new task is a new folder, not an edit of the study."""

from __future__ import annotations

import functools
import importlib
import pkgutil

from sctqp.errors import InvalidParameterError
from sctqp.tasks.task import Task

__all__ = ["get_task", "task_names"]


@functools.lru_cache(maxsize=1)
def _catalogue() -> dict[str, Task]:
    import sctqp.tasks as package

    found: dict[str, Task] = {}
    for module in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if not module.ispkg:
            continue
        declared = getattr(importlib.import_module(f"{package.__name__}.{module.name}"), "TASKS", ())
        for task in declared:
            if not isinstance(task, Task):
                raise TypeError(f"sctqp.tasks.{module.name}.TASKS holds {task!r}, not a Task")
            if task.name in found:
                raise ValueError(f"task {task.name!r} is declared twice (sctqp.tasks.{module.name})")
            found[task.name] = task
    return found


def task_names() -> tuple[str, ...]:
    """The names of every declared task, sorted."""
    return tuple(sorted(_catalogue()))


def get_task(name: str) -> Task:
    """The task called ``name``.

    Raises:
        InvalidParameterError: no such task (the message lists the tasks).
    """
    catalogue = _catalogue()
    if not isinstance(name, str) or name not in catalogue:
        raise InvalidParameterError(f"task must be one of {task_names()}, got {name!r}")
    return catalogue[name]
