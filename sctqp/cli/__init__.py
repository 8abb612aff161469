"""Command line, one verb per step: ``sctqp record`` (demonstrations in the simulated scene), ``sctqp learn``
(a skill file from demonstrations), ``sctqp view`` (a meshcat page of a skill or template), ``sctqp teleop``
(drive it live), ``sctqp demo`` (the scripted closed-loop demo), ``sctqp study`` (the assistance study).

Every bad file or argument gives one line ``error: ...`` on stderr and exit code 2, checked before any long
work starts; the output paths are checked (folder or file as expected, writable) before anything is written.

The app and the checks the verbs share live in :mod:`sctqp.cli._app`; each verb module (``demo``, ``skills``,
``sessions``) registers its commands on it.
"""

from sctqp.cli import demo, sessions, skills  # noqa: F401  (registers the verbs)
from sctqp.cli._app import MAX_DURATION_S, MAX_SEED, MIN_DURATION_S, app
from sctqp.cli.demo import DEMO_FILES
from sctqp.cli.skills import build_view_scene

__all__ = ["DEMO_FILES", "MAX_DURATION_S", "MAX_SEED", "MIN_DURATION_S", "app", "build_view_scene"]
