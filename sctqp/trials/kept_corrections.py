"""Corrections that last: the skills a trial's correction mode deformed, kept as corrected skill files with a
record of their base skill, the room and each correction, and given to the next trial in the same room.

A room is a task's placement (task, seed, arm): the same objects where they were. :func:`keep_corrections`
writes, for each corrected skill of a finished trial, ``<skill>.npz`` (:func:`~sctqp.skills.save_skill`: the
KMP's reference and hyper-parameters, which are the base skill, and its corrections) and one ``kept.json``
that says what they are: the room, each skill's base (its learned frame, the anchor and a digest of the base
reference) and each correction (phase, method, amount, width). :func:`load_kept_corrections` reads them
back, refusing a folder kept in another room; the skills go into the next trial's
:attr:`~sctqp.trials.settings.TrialSettings.skills`.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.trials.trial import Trial

__all__ = ["KEPT_FILE", "Room", "corrected_skills", "keep_corrections", "load_kept_corrections"]

KEPT_FILE = "kept.json"
FORMAT_VERSION = 1

Room = tuple[str, int, str]
"""(task, seed, arm): where a correction was made and where it applies."""


def corrected_skills(trial: Trial) -> dict[str, Skill]:
    """The trial's skills that hold at least one correction (world frame, as the trial ran them)."""
    return {name: skill for name, skill in trial.world.skills.items() if skill.kmp.corrections}


def _digest(skill: Skill) -> str:
    """A digest of the base skill: the KMP's reference (phases, means, covariances) and hyper-parameters."""
    kmp = skill.kmp
    reference = kmp.original_reference
    hasher = hashlib.sha256()
    for array in (reference.phases, reference.means, reference.covariances):
        hasher.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    hasher.update(repr((kmp.length_scale, kmp.regularization)).encode())
    return hasher.hexdigest()[:16]


def keep_corrections(trial: Trial, folder: str | os.PathLike[str]) -> list[Path]:
    """Write the trial's corrected skills and their record into ``folder`` (created); returns the skill files.

    Raises:
        InvalidParameterError: the trial corrected nothing.
    """
    skills = corrected_skills(trial)
    if not skills:
        raise InvalidParameterError("the trial corrected no skill: there is nothing to keep")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    settings = trial.settings
    setup = trial.world.setup
    record: dict[str, object] = {
        "format_version": FORMAT_VERSION,
        "room": {"task": settings.task, "seed": int(settings.seed), "arm": settings.arm},
        "anchor": [float(v) for v in setup.perceived_base],
        "skills": {},
    }
    written = []
    for name, skill in sorted(skills.items()):
        path = save_skill(skill, out / f"{name}.npz")
        written.append(path)
        snapshot = skill.kmp.corrections_snapshot()
        record["skills"][name] = {  # type: ignore[index]
            "file": path.name,
            "base_digest": _digest(skill),
            "corrections": [
                {"phase": float(phase), "method": str(method), "amount_m": [float(v) for v in amount]}
                for phase, method, amount in zip(
                    snapshot.phases, snapshot.methods, snapshot.amounts.reshape(-1, 3), strict=True
                )
            ],
        }
    (out / KEPT_FILE).write_text(json.dumps(record, indent=1) + "\n")
    return written


def load_kept_corrections(folder: str | os.PathLike[str], room: Room) -> dict[str, Skill]:
    """The corrected skills kept in ``folder`` for ``room`` (task, seed, arm).

    Raises:
        InvalidParameterError: no record in the folder, a record of another room, a skill file whose base is
            not the one recorded, or a file that does not load (one line naming it).
    """
    folder = Path(folder)
    try:
        record = json.loads((folder / KEPT_FILE).read_text())
        kept_room = (str(record["room"]["task"]), int(record["room"]["seed"]), str(record["room"]["arm"]))
        entries = dict(record["skills"])
    except FileNotFoundError:
        raise InvalidParameterError(f"{folder}: no {KEPT_FILE} (not a folder of kept corrections)") from None
    except (ValueError, KeyError, TypeError) as error:
        raise InvalidParameterError(
            f"{folder / KEPT_FILE}: not a record of kept corrections ({error})"
        ) from None
    if kept_room != tuple(room):
        raise InvalidParameterError(
            f"{folder}: these corrections were kept in the room {kept_room} (task, seed, arm), not "
            f"{tuple(room)}"
        )
    skills = {}
    for name, entry in entries.items():
        skill = load_skill(folder / str(entry["file"]))
        if _digest(skill) != entry.get("base_digest"):
            raise InvalidParameterError(
                f"{folder / entry['file']}: its base skill is not the one {KEPT_FILE} records"
            )
        skills[str(name)] = skill
    return skills
