"""Running sctqp as a person's shell would, from the tests: a fresh interpreter in this checkout, MuJoCo on
EGL, no standard input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": "egl"}


def run_python(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` in the checkout (e.g. ``"-m", "sctqp.cli", "teleop", ...``), its output captured as
    text, stdin from /dev/null, killed after ``timeout`` s."""
    return subprocess.run(
        [sys.executable, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
        stdin=subprocess.DEVNULL,
    )
