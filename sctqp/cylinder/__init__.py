"""Generalized cylinders: rotation-minimising section frames, elliptic sections, point location.

``locate_into`` is the compiled point location (numba) for other packages' kernels (the control rows call it
inside their own kernels); it writes a locate buffer laid out in :mod:`sctqp.cylinder.section_query`.
"""

from sctqp.cylinder._locate import locate_into
from sctqp.cylinder.frames import (
    arc_length_phases,
    chord_tangents,
    estimate_tangents,
    rotation_minimising_frames,
    unit_tangents,
)
from sctqp.cylinder.generalized_cylinder import GeneralizedCylinder, chi_from_confidence
from sctqp.cylinder.section_query import LOCATE_SIZE, Region, SectionQuery, query_from_buffer

__all__ = [
    "LOCATE_SIZE",
    "GeneralizedCylinder",
    "Region",
    "SectionQuery",
    "arc_length_phases",
    "chi_from_confidence",
    "chord_tangents",
    "estimate_tangents",
    "locate_into",
    "query_from_buffer",
    "rotation_minimising_frames",
    "unit_tangents",
]
