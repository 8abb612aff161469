"""The frame demonstrations and skills are expressed in: "world", or an object of the scene ("bottle": the
pick's object frame, :mod:`sctqp.tasks.pick.objects`), by name.

A demonstration CSV says its frame in a comment line before its header, ``# frame: bottle``
(:data:`FRAME_COMMENT`; :meth:`DemonstrationSet.save_csv` writes it, :func:`read_csv_frame` reads it, the
CSV loader skips it as any comment). A file that says nothing is in the frame its reader assumes ("world").
"""

from __future__ import annotations

import os
import re

from sctqp.errors import InvalidFileError, InvalidParameterError

__all__ = ["FRAME_COMMENT", "FRAME_RULE", "WORLD_FRAME", "check_frame", "frame_comment", "read_csv_frame"]

#: The frame of positions in the world (the robot's base frame).
WORLD_FRAME = "world"
#: The key of a CSV's frame comment line: ``# frame: NAME``.
FRAME_COMMENT = "frame"
#: What a frame name may be (said in errors).
FRAME_RULE = (
    "'world' or an object's name: a lowercase letter, then lowercase letters, digits or _ (at most 64)"
)
_NAME = re.compile(r"[a-z][a-z0-9_]{0,63}")
_COMMENT = re.compile(r"\s*#\s*frame\s*:(.*)", re.IGNORECASE)
_MAX_HEAD_LINES = 64
_MAX_HEAD_BYTES = 4096


def check_frame(frame: object, what: str = "frame") -> str:
    """``frame`` if it is a frame name (:data:`FRAME_RULE`); InvalidParameterError naming ``what`` if not."""
    if not (isinstance(frame, str) and _NAME.fullmatch(frame)):
        raise InvalidParameterError(f"{what} must be {FRAME_RULE}, got {frame!r:.80}")
    return frame


def frame_comment(frame: str) -> str:
    """The comment line (with its line break) that says a CSV's positions are in ``frame``."""
    return f"# {FRAME_COMMENT}: {check_frame(frame)}\n"


def read_csv_frame(path: str | os.PathLike[str]) -> str | None:
    """The frame a demonstration CSV says in a ``# frame: NAME`` comment before its header, or None.

    Only the blank and comment lines before the first other line are read (at most 64 lines of 4 kB). The
    name is checked (:data:`FRAME_RULE`; surrounding spaces dropped).

    Raises:
        InvalidFileError: unreadable, or a frame comment with a malformed name or two that disagree (the
            message names the file and the line).
    """
    found: str | None = None
    try:
        with open(path, "rb") as stream:
            for number in range(1, _MAX_HEAD_LINES + 1):
                raw = stream.readline(_MAX_HEAD_BYTES)
                line = raw.decode("utf-8", errors="replace").removeprefix("\ufeff")
                if not raw or (line.strip() and not line.lstrip().startswith("#")):
                    break
                match = _COMMENT.match(line)
                if match is None:
                    continue
                name = match.group(1).strip()
                try:
                    check_frame(name, "the frame")
                except InvalidParameterError as error:
                    raise InvalidFileError(f"{os.fspath(path)}: line {number}: {error}") from None
                if found is not None and name != found:
                    raise InvalidFileError(
                        f"{os.fspath(path)}: line {number}: says frame {name!r} after frame {found!r}"
                    )
                found = name
    except OSError as error:
        raise InvalidFileError(f"{os.fspath(path)}: cannot be read ({error.strerror or error})") from None
    return found
