"""What ``sctqp teleop`` drives: the bundled skill, a skill file (.npz) or a template file (.toml).

:func:`source_problem` says in one line what is wrong with a path before anything opens it (a directory, a
symlink loop, a FIFO, a missing file each have their own message; a FIFO is never opened, so nothing
blocks); :func:`load_source` reads a skill, :func:`load_template_source` a template with its skill files.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import numpy as np

from sctqp.errors import InvalidFileError
from sctqp.skills import Skill, load_skill
from sctqp.templates.files import LoadedTemplate, load_template

__all__ = [
    "BUNDLED",
    "SKILL_SUFFIX",
    "TEMPLATE_SUFFIX",
    "check_source",
    "is_template",
    "load_source",
    "load_template_source",
    "source_problem",
]

#: The special source meaning "the skill learned from the bundled example demonstrations (seed 0)".
BUNDLED = Path("bundled")
SKILL_SUFFIX = ".npz"
TEMPLATE_SUFFIX = ".toml"
_ALLOWED = f"give a skill file ({SKILL_SUFFIX}), a template file ({TEMPLATE_SUFFIX}) or 'bundled'"


def _kind(path: Path) -> str:
    return "template file" if path.suffix.lower() == TEMPLATE_SUFFIX else "skill file"


def source_problem(path: Path, kind: str | None = None) -> str | None:
    """What is wrong with ``path`` as a file to read, in one line naming it (None: a readable regular file).

    Only ``lstat``/``stat`` and ``access`` are called: a FIFO or a device is never opened. ``kind``: what the
    file should be ("skill file", "template file", "key script"...; default: from the suffix).
    """
    kind = kind or _kind(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            return f"{path}: a symlink to a missing file ({os.readlink(path)}), not a {kind}"
        return f"{path}: no such file"
    except NotADirectoryError:
        return f"{path}: no such file (a parent of the path is not a directory)"
    except OSError as error:
        if error.errno == errno.ELOOP:
            return f"{path}: is a symlink loop, not a {kind}"
        return f"{path}: cannot be read ({error.strerror or error})"
    if stat.S_ISDIR(info.st_mode):
        return f"{path}: is a directory, not a {kind}"
    if stat.S_ISFIFO(info.st_mode):
        return f"{path}: is a FIFO (named pipe), not a {kind}; give a regular file"
    if stat.S_ISSOCK(info.st_mode):
        return f"{path}: is a socket, not a {kind}; give a regular file"
    if not stat.S_ISREG(info.st_mode):
        return f"{path}: is a device, not a {kind}; give a regular file"
    if not os.access(path, os.R_OK):
        return f"{path}: cannot be read (permission denied)"
    return None


def check_source(source: Path) -> None:
    """Cheap checks of ``source`` before anything is loaded.

    Raises:
        InvalidFileError: not a readable regular file (a directory, a FIFO...: said first), a suffix other
            than .npz or .toml, a missing file (the message names the file and says what it is).
    """
    if source == BUNDLED:
        return
    problem = source_problem(source)
    if problem is not None and os.path.lexists(source):  # what is there is not a file: say what it is
        raise InvalidFileError(problem)
    if source.suffix.lower() not in (SKILL_SUFFIX, TEMPLATE_SUFFIX):
        raise InvalidFileError(f"{source}: must end with {SKILL_SUFFIX} or {TEMPLATE_SUFFIX} ({_ALLOWED})")
    if problem is not None:
        raise InvalidFileError(problem)


def is_template(source: Path) -> bool:
    """True when ``source`` names a template file (.toml, any case)."""
    return source != BUNDLED and source.suffix.lower() == TEMPLATE_SUFFIX


def load_source(source: Path) -> Skill:
    """The approach skill of ``source``: :data:`BUNDLED`, or a skill file (:func:`~sctqp.skills.load_skill`).

    Raises:
        SctqpError: a missing or unreadable file, a template file (use :func:`load_template_source`), a
            file that is not a skill (the message names the file).
    """
    check_source(source)
    if source == BUNDLED:
        from sctqp.demos import load_example_demonstrations

        return Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), name="approach")
    if is_template(source):
        raise InvalidFileError(f"{source}: a template file, not a skill file (load_template_source reads it)")
    return load_skill(source)


def load_template_source(source: Path) -> LoadedTemplate:
    """The template file ``source`` and its skill files (:func:`sctqp.templates.files.load_template`).

    Raises:
        SctqpError: one line naming the file (or the state and its skill file) and the problem.
    """
    check_source(source)
    if not is_template(source):
        raise InvalidFileError(f"{source}: not a template file (give a {TEMPLATE_SUFFIX} file)")
    return load_template(source)
