"""C3's correction by driving: while the correction mode is on, the user's command still moves the arm and its
part across the path bends the path at the arm
(docs/decisions/0070-correction-by-driving.md)."""

from __future__ import annotations

import math

import numpy as np

from sctqp.control.controller import SharedController
from sctqp.errors import SctqpError
from sctqp.skill import Skill

__all__ = ["CORRECTION_PERIOD", "CORRECTION_RECENTRE", "steer_correction"]

#: C3: a correction step every CORRECTION_PERIOD s; the bump restarts at the arm once the arm's mean point is
#: CORRECTION_RECENTRE m from the bump's centre.
CORRECTION_PERIOD = 0.02
CORRECTION_RECENTRE = 0.03


def steer_correction(
    skill: Skill, controller: SharedController, command: object, step: float, centre_phase: float
) -> float:
    """One step (``step`` s) of C3's correction by driving; returns the correction's centre phase.

    The command's part across the path's tangent at the arm deforms the skill's mean there (the active
    correction, restarted at the arm's phase when its centre has fallen CORRECTION_RECENTRE m behind), and
    the controller gets the deformed cylinder with its section velocity, so the wall carries the arm; the
    command itself still moves the arm (along the path). A refused step keeps the skill as it was."""
    device = command if isinstance(command, np.ndarray) else None
    if device is None or device.shape != (3,) or not np.all(np.isfinite(device)):
        return centre_phase
    u = np.clip(device, -1.0, 1.0)
    query = controller.last_query
    phase = centre_phase if query is None else min(max(float(query.phase), 0.0), 1.0)
    means = skill.kmp.predict_mean(np.array([max(phase - 0.01, 0.0), min(phase + 0.01, 1.0), centre_phase]))
    here = skill.kmp.predict_mean(np.array([phase]))[0]
    tangent = means[1] - means[0]
    length = float(np.linalg.norm(tangent))
    if length > 1e-9:
        tangent /= length
        u = u - float(u @ tangent) * tangent
    try:
        if float(np.linalg.norm(here - means[2])) > CORRECTION_RECENTRE:
            skill.end_correction()
            skill.begin_correction(phase)
            centre_phase = phase
        skill.correct(u, step)
        velocity = skill.section_velocity(phase, step) if step > 0.0 else None
        if velocity is not None:
            limit = 0.9 * (controller.config.objective.slack_max - controller.config.rows.recovery_speed)
            speed = float(np.linalg.norm(velocity))
            if not math.isfinite(speed):
                velocity = None
            elif speed > limit:
                velocity = velocity * (limit / speed)
        controller.set_cylinder(skill.cylinder, velocity)
    except SctqpError:  # a refused step keeps the skill as it was, like CorrectionSupervisor
        pass
    return centre_phase
