"""Demonstrations: validation, phase normalisation, resampling, CSV/NPZ io and a synthetic generator."""

from sctqp.demos.demonstration import CSV_HEADER, Demonstration, DemonstrationSet
from sctqp.demos.synthetic import (
    example_demonstrations_path,
    load_example_demonstrations,
    make_approach_demonstrations,
    write_example_demonstrations,
)

__all__ = [
    "CSV_HEADER",
    "Demonstration",
    "DemonstrationSet",
    "example_demonstrations_path",
    "load_example_demonstrations",
    "make_approach_demonstrations",
    "write_example_demonstrations",
]
