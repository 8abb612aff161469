"""The study's autonomous reference: a command towards the active tube's mean a little ahead of the arm
(condition "auto" of :func:`sctqp.study.trial.run_trial`; it ignores the user)."""

from __future__ import annotations

import numpy as np

from sctqp.control.controller import SharedController

__all__ = ["REFERENCE_LOOKAHEAD", "REFERENCE_REACH", "arc_lengths", "reference_command"]

#: The autonomous reference commands full speed from this distance (m) to its target on the mean.
REFERENCE_REACH = 0.01
REFERENCE_LOOKAHEAD = 0.02

_ARCS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def arc_lengths(centres: np.ndarray) -> np.ndarray:
    """(n,) m, the directrix's cumulative chord length at its (n, 3) centres (cached per centres array: the
    autonomous reference asks for it every tick)."""
    cached = _ARCS.get(id(centres))
    if cached is not None and cached[0] is centres:
        return cached[1]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres, axis=0), axis=1))])
    if len(_ARCS) >= 16:
        _ARCS.clear()
    _ARCS[id(centres)] = (centres, arc)
    return arc


def reference_command(controller: SharedController, position: np.ndarray) -> np.ndarray:
    """The autonomous reference: a unit-bounded command towards the active tube's directrix point
    REFERENCE_LOOKAHEAD m (arc length) ahead of the end effector's section."""
    cylinder = controller.cylinder
    query = controller.last_query
    centres = cylinder.centers
    arc = arc_lengths(centres)
    here = 0.0 if query is None else float(arc[min(max(int(query.index), 0), arc.shape[0] - 1)])
    ahead = min(here + REFERENCE_LOOKAHEAD, float(arc[-1]))
    target = np.array([np.interp(ahead, arc, centres[:, i]) for i in range(3)])
    command = (target - position) / REFERENCE_REACH
    norm = float(np.linalg.norm(command))
    return command / norm if norm > 1.0 else command
