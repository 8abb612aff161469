"""Regenerate the bundled example demonstrations: ``python -m sctqp.demos.make_example [path]``."""

from __future__ import annotations

import sys

from sctqp.demos.synthetic import write_example_demonstrations

if __name__ == "__main__":
    print(f"wrote {write_example_demonstrations(sys.argv[1] if len(sys.argv) > 1 else None)}")
