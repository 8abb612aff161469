"""Running sctqp as a person's shell would, from the tests: a fresh interpreter in this checkout, MuJoCo on
EGL, no standard input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": "egl"}


def run_python(
    *args: str, timeout: float = 60.0, env: dict[str, str | None] | None = None
) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` in the checkout (e.g. ``"-m", "sctqp.cli", "teleop", ...``), its output captured as
    text, stdin from /dev/null, killed after ``timeout`` s; ``env`` sets (or, with None, removes)
    variables of the environment."""
    environment = dict(ENV)
    for name, value in (env or {}).items():
        if value is None:
            environment.pop(name, None)
        else:
            environment[name] = value
    return subprocess.run(
        [sys.executable, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=environment,
        stdin=subprocess.DEVNULL,
    )
