"""Live teleoperation: a person drives the simulated arm (keyboard or gamepad), paced to the wall clock.

:func:`sctqp.teleop.run.run_teleop` is the entry point (``python -m sctqp.teleop``); :mod:`.pacing` paces
the loop and counts missed deadlines, :mod:`.keyboard` reads a raw terminal with key-repeat handled,
:mod:`.gamepad` a 2-axis joystick through evdev, :mod:`.script` timed keys without a terminal, :mod:`.inputs`
chooses among them, :mod:`.sources` reads what is driven (a skill or template file), :mod:`.live_view` draws
the meshcat view and :mod:`.status_line` formats the terminal's status line.
"""
