"""Skills: a KMP and the generalized cylinder derived from it, with the correction mode
(:class:`Skill`), and their files (:func:`save_skill`, :func:`load_skill`: versioned, pickle-free npz)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from sctqp.skills.files import SKILL_FORMAT, SKILL_FORMAT_VERSION, load_skill, save_skill
from sctqp.skills.skill import (
    CORRECTION_METHODS,
    DEFAULT_CORRECTION_METHOD,
    DEFAULT_CORRECTION_WIDTH,
    FOLD_FLOOR,
    MAX_SECTIONS,
    CorrectionStep,
    Skill,
)

__all__ = [
    "CORRECTION_METHODS",
    "DEFAULT_CORRECTION_METHOD",
    "DEFAULT_CORRECTION_WIDTH",
    "FOLD_FLOOR",
    "MAX_SECTIONS",
    "SKILL_FORMAT",
    "SKILL_FORMAT_VERSION",
    "CorrectionStep",
    "Skill",
    "load_skill",
    "save_skill",
]


# Deprecated for one release: Skill.save / Skill.load (the file format depends on the skill, so the skill
# class does not call it; these shims are attached here, where both are known).
def _deprecated_save(self: Skill, path: str | os.PathLike[str]) -> Path:
    """Deprecated: use :func:`sctqp.skills.save_skill` (``save_skill(skill, path)``)."""
    warnings.warn(
        "Skill.save is deprecated; use sctqp.skills.save_skill(skill, path)", DeprecationWarning, stacklevel=2
    )
    return save_skill(self, path)


def _deprecated_load(path: str | os.PathLike[str]) -> Skill:
    """Deprecated: use :func:`sctqp.skills.load_skill` (``load_skill(path)``)."""
    warnings.warn(
        "Skill.load is deprecated; use sctqp.skills.load_skill(path)", DeprecationWarning, stacklevel=2
    )
    return load_skill(path)


Skill.save = _deprecated_save  # type: ignore[attr-defined]
Skill.load = staticmethod(_deprecated_load)  # type: ignore[attr-defined]
