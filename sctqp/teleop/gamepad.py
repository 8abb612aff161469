"""Gamepad or joystick input through evdev (optional): a 2-axis stick and buttons, with mode switching.

Like a wheelchair joystick, the stick has two axes and a mode button cycles what they command:

- mode "xy": stick forward/back = +x/-x, left/right = +y/-y (world frame);
- mode "z": stick forward/back = +z/-z (up/down).

While placing a correction's preview point, stick forward/back moves the point along the skill in any mode.
The button layout (:data:`BUTTON_ACTIONS`) covers gamepads (BTN_SOUTH...) and joysticks (BTN_TRIGGER...).
Event codes are Linux's (linux/input-event-codes.h), so :class:`JoystickState` works without evdev.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sctqp.errors import SctqpError
from sctqp.teleop.keyboard import Intent

__all__ = [
    "BUTTON_ACTIONS",
    "GAMEPAD_HELP",
    "MODES",
    "GamepadInput",
    "GamepadUnavailableError",
    "JoystickState",
    "open_gamepad",
]

EV_KEY = 0x01
EV_ABS = 0x03
ABS_X = 0x00
ABS_Y = 0x01
MODES = ("xy", "z")
#: Button code -> action (gamepad names first, then the joystick buttons at the same place).
BUTTON_ACTIONS: dict[int, str] = {
    0x130: "mode",  # BTN_SOUTH (A)
    0x131: "gripper",  # BTN_EAST (B)
    0x134: "correct",  # BTN_WEST (X)
    0x133: "next_state",  # BTN_NORTH (Y)
    0x136: "previous_state",  # BTN_TL
    0x137: "stop",  # BTN_TR
    0x138: "narrower",  # BTN_TL2
    0x139: "wider",  # BTN_TR2
    0x13A: "reset",  # BTN_SELECT
    0x13B: "quit",  # BTN_START
    0x120: "mode",  # BTN_TRIGGER
    0x121: "gripper",  # BTN_THUMB
    0x122: "correct",  # BTN_THUMB2
    0x123: "next_state",  # BTN_TOP
    0x124: "previous_state",  # BTN_TOP2
    0x125: "reset",  # BTN_PINKIE
    0x126: "narrower",  # BTN_BASE
    0x127: "wider",  # BTN_BASE2
    0x12B: "quit",  # BTN_BASE6
}
GAMEPAD_HELP = (
    "gamepad: stick = move (mode xy: forward/back +x/-x, left/right +y/-y; mode z: forward/back up/down)\n"
    "         A/trigger mode | B/thumb gripper | X/thumb2 correction | Y/top next state | "
    "LB/top2 previous state\n"
    "         LT RT/base base2 width narrower/wider | RB stop | Select/pinkie reset | Start/base6 quit"
)


class GamepadUnavailableError(SctqpError, RuntimeError):
    """No gamepad can be used: evdev is not installed, or no device with two axes and buttons is readable."""


@dataclass
class JoystickState:
    """The stick's axes and the mode, from raw (type, code, value) input events.

    axis_ranges: code -> (min, max) raw values of ABS_X and ABS_Y; deadzone: fraction of the half-range
    ignored around the centre.
    """

    axis_ranges: dict[int, tuple[int, int]]
    deadzone: float = 0.15
    mode: str = "xy"
    _axes: dict[int, float] = field(default_factory=dict, init=False, repr=False)
    _actions: list[str] = field(default_factory=list, init=False, repr=False)

    def handle(self, event_type: int, code: int, value: int) -> None:
        """Take one input event; a button press (value 1) queues its action, "mode" switches the mode."""
        if event_type == EV_ABS and code in self.axis_ranges:
            low, high = self.axis_ranges[code]
            centre, half = 0.5 * (low + high), 0.5 * (high - low)
            normalised = 0.0 if half <= 0 else min(max((value - centre) / half, -1.0), 1.0)
            if abs(normalised) < self.deadzone:
                normalised = 0.0
            else:  # rescale so the output starts at 0 at the deadzone's edge
                magnitude = (abs(normalised) - self.deadzone) / (1.0 - self.deadzone)
                normalised = math.copysign(magnitude, normalised)
            self._axes[code] = normalised
        elif event_type == EV_KEY and value == 1 and code in BUTTON_ACTIONS:
            action = BUTTON_ACTIONS[code]
            if action == "mode":
                self.mode = MODES[(MODES.index(self.mode) + 1) % len(MODES)]
            self._actions.append(action)

    def centre(self) -> None:
        """Forget the axes (the stick reads as centred), e.g. when the device is gone."""
        self._axes.clear()

    def intent(self) -> Intent:
        """The current command (3,) in [-1, 1] for the mode, the preview direction, the queued actions."""
        forward = -self._axes.get(ABS_Y, 0.0)  # evdev's y axis grows towards the person
        right = self._axes.get(ABS_X, 0.0)
        axes = np.zeros(3)
        if self.mode == "xy":
            axes[0], axes[1] = forward, -right
        else:
            axes[2] = forward
        actions, self._actions = self._actions, []
        return Intent(axes=axes, preview=forward, actions=actions)


class GamepadInput:
    """A readable evdev device, polled without blocking. Build it with :func:`open_gamepad`."""

    def __init__(self, device: Any, state: JoystickState) -> None:
        self.device = device
        self.state = state
        self.name = str(getattr(device, "name", "gamepad"))

    def poll(self) -> Intent:
        """Read every pending event (never blocks) and return the intent."""
        try:
            while True:
                event = self.device.read_one()
                if event is None:
                    break
                self.state.handle(int(event.type), int(event.code), int(event.value))
        except OSError:  # unplugged: the stick reads as centred; the loop goes on (the keyboard still quits)
            self.state.centre()
        return self.state.intent()

    def close(self) -> None:
        try:
            self.device.close()
        except Exception:  # closing an unplugged device may fail; nothing to do
            pass


def open_gamepad() -> GamepadInput:
    """The first readable input device with ABS_X, ABS_Y and buttons.

    Raises:
        GamepadUnavailableError: evdev is not installed, or no such device is plugged in and readable.
    """
    try:
        import evdev
    except ImportError:
        raise GamepadUnavailableError(
            "no gamepad input: the Python package evdev is not installed; install it with "
            "pip install 'sctqp[gamepad]' (Linux; it builds with a C compiler and the kernel's input headers)"
        ) from None
    for path in evdev.list_devices():
        try:
            device = evdev.InputDevice(path)
        except OSError:
            continue
        capabilities = device.capabilities(absinfo=True)
        absolute = dict(capabilities.get(EV_ABS, []))
        if ABS_X in absolute and ABS_Y in absolute and capabilities.get(EV_KEY):
            ranges = {code: (int(absolute[code].min), int(absolute[code].max)) for code in (ABS_X, ABS_Y)}
            return GamepadInput(device, JoystickState(ranges))
        device.close()
    raise GamepadUnavailableError(
        "no gamepad or joystick found: no readable /dev/input/event* device has two axes and buttons"
    )
