"""Deprecated (one release): the pick's tasks moved to :mod:`sctqp.tasks.pick` (objects, placement, success)
and :mod:`sctqp.tasks` (tasks as data). ``TASKS`` here stays the study's task names."""

from __future__ import annotations

from sctqp import moved_attributes
from sctqp.tasks.pick import PICK_TASKS

__all__ = ["TASKS"]

TASKS = PICK_TASKS

__getattr__ = moved_attributes(
    __name__,
    "sctqp.tasks.pick",
    (
        "BOTTLE_HEIGHT",
        "BOTTLE_NOMINAL_BASE",
        "BOTTLE_RADIUS",
        "BOX_HALF_SIZE",
        "GRASP_OFFSET",
        "LIFT_HEIGHT",
        "PERCEPTION_ERRORS",
        "PREGRASP_OFFSET",
        "SUCCESS_LIFT",
        "SUCCESS_TILT_DEG",
        "bottle_base",
        "bottle_tilt",
        "place_bottle",
        "place_box",
        "sample_task",
    ),
)
