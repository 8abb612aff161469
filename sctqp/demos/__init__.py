"""Demonstrations: validation, phase normalisation, resampling, CSV/NPZ io and a synthetic generator;
orientation demonstrations (unit quaternions over time, :mod:`sctqp.demos.orientation`)."""

from sctqp.demos.demonstration import CSV_HEADER, Demonstration, DemonstrationSet
from sctqp.demos.orientation import (
    ORIENTATION_CSV_HEADER,
    OrientationDemonstration,
    OrientationDemonstrationSet,
)
from sctqp.demos.synthetic import (
    example_demonstrations_path,
    load_example_demonstrations,
    make_approach_demonstrations,
    write_example_demonstrations,
)

__all__ = [
    "CSV_HEADER",
    "ORIENTATION_CSV_HEADER",
    "Demonstration",
    "DemonstrationSet",
    "OrientationDemonstration",
    "OrientationDemonstrationSet",
    "example_demonstrations_path",
    "load_example_demonstrations",
    "make_approach_demonstrations",
    "write_example_demonstrations",
]
