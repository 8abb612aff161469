"""The trial pipeline: one task, one condition and one user in the MuJoCo scene, a tick at a time.

- :mod:`~sctqp.trials.settings`: :class:`TrialSettings`, the conditions and interfaces;
- :mod:`~sctqp.trials.world`: the task placed in the arm's scene (:func:`build_world`);
- :mod:`~sctqp.trials.conditions`: C0-C3 and the autonomous reference, one class each;
- :mod:`~sctqp.trials.trial`: :class:`Trial`, the tick (view, user, interface, controller, arm, logs);
- :mod:`~sctqp.trials.metrics`: what a trial measures, :class:`TrialResult`;
- :mod:`~sctqp.trials.view`: what a user sees and does (:class:`PersonView`, :class:`UserOutput`);
- :mod:`~sctqp.trials.corrections`, :mod:`~sctqp.trials.reference`: the correction mode, the autonomous
  reference.

Front ends: the study (:func:`sctqp.study.trial.run_trial`, simulated users and time) and the live session
(:mod:`sctqp.teleop.session`, a device and the wall clock).
"""

from sctqp.trials.conditions import Condition, make_condition, workspace_cylinder
from sctqp.trials.metrics import TrialResult
from sctqp.trials.settings import CONDITIONS, INTERFACES, TrialSettings, study_config
from sctqp.trials.trial import Trial, User
from sctqp.trials.view import BUTTONS, PersonView, UserOutput
from sctqp.trials.world import TrialWorld, build_world

__all__ = [
    "BUTTONS",
    "CONDITIONS",
    "INTERFACES",
    "Condition",
    "PersonView",
    "Trial",
    "TrialResult",
    "TrialSettings",
    "TrialWorld",
    "User",
    "UserOutput",
    "build_world",
    "make_condition",
    "study_config",
    "workspace_cylinder",
]
