"""The study's front end of the trial pipeline: a simulated user in simulated time.

:func:`run_trial` runs one :class:`~sctqp.trials.trial.Trial` of a task, a condition and a user to its end
and returns its metrics, with one BLAS thread (:mod:`sctqp.learning.threads`: a trial's result does not
depend on the process's thread settings). Any callable ``user(view: PersonView) -> UserOutput``
(:mod:`sctqp.trials.view`) drives it; the conditions are those of :mod:`sctqp.trials.conditions`.
"""

from __future__ import annotations

from sctqp import moved_attributes
from sctqp.errors import InvalidParameterError
from sctqp.learning.threads import with_one_blas_thread
from sctqp.skills import Skill
from sctqp.trials.conditions import workspace_cylinder
from sctqp.trials.metrics import DEADLOCK_TIME, WALL_LEVEL, TrialResult
from sctqp.trials.settings import CAP_MARGIN, CONDITIONS, INTERFACES, TrialSettings, study_config
from sctqp.trials.trial import Trial, User

__all__ = [
    "CAP_MARGIN",
    "CONDITIONS",
    "DEADLOCK_TIME",
    "INTERFACES",
    "WALL_LEVEL",
    "TrialResult",
    "run_trial",
    "study_config",
    "workspace_cylinder",
]

__getattr__ = moved_attributes(
    __name__,
    "sctqp.tasks.pick",
    ("PICK_SKILLS", "build_pick_states", "load_pick_demonstrations", "pick_skills"),
)


@with_one_blas_thread
def run_trial(
    task: str,
    condition: str,
    user: User,
    seed: int,
    *,
    interface: str = "3axis",
    severity: str = "none",
    max_time: float = 60.0,
    perception_error: float = 0.0,
    displacement: float | None = None,
    control_rate: float = 100.0,
    skill_seed: int = 0,
    stop_on_success: bool = True,
    arm: str = "panda",
    orientation: str = "hold",
    skills: dict[str, Skill] | None = None,
) -> TrialResult:
    """Run one trial and measure it.

    Args:
        task: "T1", "T2" or "T3" (:mod:`sctqp.tasks.pick`); condition: one of :data:`CONDITIONS`.
        user: ``user(PersonView) -> UserOutput``, called every control tick (anything but a UserOutput, or a
            None command, counts as no new sample: the controller goes stale and stops).
        seed: the trial's placement (T2's bottle, the perception error's direction); the user is seeded by
            whoever makes it.
        interface: "3axis" or "2axis" (a mode switch between "xy" and "z"); severity: a label stored in the
            result. max_time: s; perception_error: m, T2's error of the perceived bottle position;
            displacement: m, T2's bottle displacement (None: uniform in [0, 0.1]).
        control_rate: Hz, a divisor of the 1 kHz physics rate. skill_seed: seeds the skills' learning.
        stop_on_success: end the trial at success (else it runs to max_time; time_s stays the completion
            time). A trial always ends when the box is touched or the bottle has fallen (tilt > 60 degrees).
        arm: the bundled arm, "panda", "jaco2" or "ur5" (:mod:`sctqp.sim.arms`), started hand down.
        orientation: "hold" (each state keeps the orientation it enters with; the study's setting) or
            "track" (not C0: the template's states follow the skills' learned orientation inside their
            orientation cones, :func:`sctqp.tasks.pick.build_pick_states`).
        skills: skill name -> world-frame Skill replacing the task's anchored one (e.g. the corrected skills
            a first trial kept, condition C3b), or None.

    Raises:
        InvalidParameterError: an unknown task, condition or interface, a user that is not callable, a time
            that is not > 0 (:class:`~sctqp.trials.settings.TrialSettings`).
    """
    if not callable(user):
        raise InvalidParameterError(f"user must be callable(PersonView) -> UserOutput, got {user!r}")
    settings = TrialSettings(
        task, condition, seed, interface, severity, max_time, perception_error, displacement, control_rate,
        skill_seed, stop_on_success, arm, orientation, skills
    )  # fmt: skip
    trial = Trial(settings)
    while not trial.done:
        trial.tick(user)
    return trial.result()
