"""The driver seam: what the control tick needs from an arm, simulated or real (see
docs/decisions/0080-driver-seam.md).

An :class:`ArmDriver` reads joint positions with a timestamp and takes joint velocities; its
:class:`VelocityWatchdog` stops the arm (velocity zero) at the ``watchdog_ticks``-th consecutive control
period without a new velocity, so that a late or dead controller cannot leave the arm moving.
:class:`MujocoArmDriver` is the driver of a :class:`sctqp.sim.MujocoArm` (simulated time);
:func:`control_tick` is one tick through a driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from sctqp.errors import InvalidParameterError

if TYPE_CHECKING:
    from sctqp.control.status import StepResult
    from sctqp.sim.scene import MujocoArm

__all__ = ["ArmDriver", "JointReading", "MujocoArmDriver", "VelocityWatchdog", "control_tick"]

DEFAULT_WATCHDOG_TICKS = 3


@dataclass(frozen=True, slots=True)
class JointReading:
    """Joint positions q (nq,) (the robot model's configuration, rad) measured at ``timestamp`` (s, the
    driver's clock, the one commands are stamped with)."""

    q: np.ndarray
    timestamp: float


@runtime_checkable
class ArmDriver(Protocol):
    """An arm as the control tick sees it.

    nq, nv: configuration and velocity sizes (those of the RobotModel the controller uses); control_period: s.
    """

    nq: int
    nv: int
    control_period: float

    def read(self) -> JointReading:
        """The latest joint positions and the time they were measured."""
        ...

    def send_velocity(self, v: np.ndarray) -> None:
        """Command joint velocity v (nv,) rad/s until the next command or until the watchdog stops the arm."""
        ...

    @property
    def stopped(self) -> bool:
        """True while the watchdog holds the arm (no velocity arrived in time); a new command releases it."""
        ...


class VelocityWatchdog:
    """Counts consecutive control periods that began without a new velocity; ``expired`` at the ``ticks``-th
    (the last command is carried over for ticks - 1 periods at most).

    A real driver runs this in the arm's own loop (at the arm's rate, on the arm's clock), not in the
    controller's process: the point is to stop the arm when that process is late or gone.
    """

    def __init__(self, ticks: int = DEFAULT_WATCHDOG_TICKS) -> None:
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
            raise InvalidParameterError(f"watchdog ticks must be an integer >= 1, got {ticks!r}")
        self.ticks = ticks
        self.missed = 0  # consecutive periods begun without a new command
        self.trips = 0  # how many times it has stopped the arm

    def command_arrived(self) -> None:
        self.missed = 0

    def period_without_command(self) -> bool:
        """Count one period begun without a new command; True exactly when it makes the watchdog expire
        (stop the arm now)."""
        self.missed += 1
        if self.missed == self.ticks:
            self.trips += 1
            return True
        return False

    @property
    def expired(self) -> bool:
        return self.missed >= self.ticks


class MujocoArmDriver:
    """The driver of a simulated arm: a MujocoArm advanced one control period at a time by :meth:`advance`.

    arm: the MujocoArm (its RobotModel must have nq = nv, the MJCF model); control_period: s, a whole number
    of physics steps; watchdog_ticks: periods without a command after which the arm is commanded to stop.
    """

    def __init__(
        self, arm: MujocoArm, control_period: float, *, watchdog_ticks: int = DEFAULT_WATCHDOG_TICKS
    ) -> None:
        ratio = control_period / arm.timestep if math.isfinite(control_period) else math.nan
        substeps = round(ratio) if math.isfinite(ratio) else 0
        if substeps < 1 or abs(ratio - substeps) > 1e-9 * max(1.0, ratio):
            raise InvalidParameterError(
                f"control_period must be a whole number (>= 1) of physics steps of {arm.timestep} s, got "
                f"{control_period!r}"
            )
        self.arm = arm
        self.nq = int(arm.robot.nq)
        self.nv = int(arm.robot.nv)
        self.control_period = float(control_period)
        self.substeps = substeps
        self.watchdog = VelocityWatchdog(watchdog_ticks)
        self._zero = np.zeros(self.nv)
        self._fresh = False  # a command arrived since the last period began

    def read(self) -> JointReading:
        return JointReading(np.array(self.arm.q(), dtype=np.float64), self.arm.time)

    def send_velocity(self, v: np.ndarray) -> None:
        """Command v (nv,) rad/s (held until the next command; a non-finite v holds the arm, see MujocoArm).

        Raises:
            InvalidParameterError: v of the wrong shape.
        """
        self.arm.apply_joint_velocity(v, None)
        self.watchdog.command_arrived()
        self._fresh = True

    @property
    def stopped(self) -> bool:
        return self.watchdog.expired

    def advance(self) -> None:
        """Simulate one control period; a period begun without a new command counts for the watchdog, which
        commands zero velocity when it expires."""
        if self._fresh:
            self._fresh = False
        elif self.watchdog.period_without_command():
            self.arm.apply_joint_velocity(self._zero, None)
        self.arm.step(self.substeps)


def control_tick(controller: Any, driver: ArmDriver, command: Any, command_time: float) -> StepResult:
    """One tick through a driver: read q, ``controller.step`` at the reading's timestamp, send the velocity.

    controller: a SharedController for the driver's arm; command (3,), command_time (s, the driver's clock).
    Never raises (the controller's step does not; a driver that raises on send is the driver's fault).
    """
    reading = driver.read()
    result = controller.step(reading.q, command, command_time, reading.timestamp)
    driver.send_velocity(result.velocity)
    return result
