"""Generalized cylinders: rotation-minimising section frames, elliptic sections, point location, QP rows."""

from sctqp.cylinder.frames import (
    arc_length_phases,
    chord_tangents,
    estimate_tangents,
    rotation_minimising_frames,
    unit_tangents,
)
from sctqp.cylinder.generalized_cylinder import GeneralizedCylinder, SectionQuery, chi_from_confidence

__all__ = [
    "GeneralizedCylinder",
    "SectionQuery",
    "arc_length_phases",
    "chi_from_confidence",
    "chord_tangents",
    "estimate_tangents",
    "rotation_minimising_frames",
    "unit_tangents",
]
