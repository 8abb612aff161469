"""What a simulated (or real) user sees and does at a tick: the contract between users and trials.

A user is any callable ``user(view: PersonView) -> UserOutput``. It sees what a person sees: the scene (the
end effector, the gripper, the objects where they really are), the template's state shown on the display and
the joystick's mode; never the tube, its tangent or the state's goal. A user model adds its own errors
(perception bias, noise, tremor, delay...) to what it sees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sctqp.tasks.pick.objects import bottle_base, bottle_sizes

__all__ = ["BUTTONS", "PersonView", "PersonViewUser", "UserOutput"]

#: Buttons a user can press (a press is an event of one tick): "gripper" toggles the gripper (open <-> close)
#: where the condition lets the user operate it; "mode" switches a 2-axis joystick between its "xy" and "z"
#: modes; "back" steps the template back one state; "correct" enters or leaves the correction mode.
BUTTONS = frozenset({"gripper", "mode", "back", "correct"})


@dataclass(frozen=True)
class PersonView:
    """The scene as a person sees it at one tick (SI units, world frame).

    time: s since the trial started; ee_position: (3,) m, the hand (between the fingertips);
    gripper_opening: m between the fingers; objects: name -> (3,) m, the true positions of the task's objects
    (e.g. "bottle": the bottle's base centre on the table; "box" when there is one) - the user model perceives
    them with its own bias; object_sizes: name -> (3,) m, the objects' extents (e.g. bottle diameter,
    diameter, height); state: the template state shown on the display (None without a template);
    joystick_mode: "xy" or "z" for a 2-axis joystick, "xyz" for a 3-axis one; correcting: the correction mode
    is on.
    """

    time: float
    ee_position: np.ndarray
    gripper_opening: float
    objects: Mapping[str, np.ndarray]
    object_sizes: Mapping[str, np.ndarray] = field(default_factory=dict)
    state: str | None = None
    joystick_mode: str = "xyz"
    correcting: bool = False


@dataclass(frozen=True)
class UserOutput:
    """What a user does at one tick: the device's axes and the buttons pressed this tick.

    command: (3,) in [-1, 1] as the device sends it (a 2-axis joystick sends its two axes as [x, y, 0]; the
    trial maps them according to the joystick mode), or None for "no new sample" (the controller goes stale);
    buttons: names from :data:`BUTTONS` pressed this tick.
    """

    command: np.ndarray | None
    buttons: frozenset[str] = frozenset()


class PersonViewUser:
    """A person model (``person(PersonView) -> UserOutput``, e.g. :class:`sctqp.study.users.PickIntent`) as a
    closed-loop user ``(t, observation) -> command`` of :class:`sctqp.sim.loop.ClosedLoop` in the pick's scene
    on the Panda: it sees what a person sees (the hand, the gripper opening, the bottle where it stands, the
    template's state), never the tube; its button presses are raised as template events ("gripper")."""

    def __init__(self, person: Any, arm: Any, template: Any = None) -> None:
        self.person = person
        self.arm = arm
        self.template = template

    def __call__(self, t: float, observation: Any) -> np.ndarray | None:
        data, model = self.arm.data, self.arm.model
        opening = sum(
            float(data.qpos[model.joint(n).qposadr[0]])
            for n in ("panda_finger_joint1", "panda_finger_joint2")
        )
        view = PersonView(
            time=float(t),
            ee_position=np.asarray(observation.ee_position, dtype=np.float64),
            gripper_opening=opening,
            objects={"bottle": bottle_base(self.arm)},
            object_sizes={"bottle": bottle_sizes()},
            state=None if self.template is None else self.template.active.name,
        )
        output = self.person(view)
        if self.template is not None:
            for button in output.buttons:
                self.template.raise_event(button)
        return output.command
