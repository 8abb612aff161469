"""sctqp: shared control skills for assistive robot arms.

Learn a Kernelized Movement Primitive from end-effector demonstrations, derive a Generalized Cylinder from it,
and enforce that cylinder every control tick as a convex QP on joint velocities.
"""

from sctqp.errors import InvalidDemonstrationError, InvalidParameterError, ModelLoadError, SctqpError

__version__ = "0.1.0"

__all__ = [
    "InvalidDemonstrationError",
    "InvalidParameterError",
    "ModelLoadError",
    "SctqpError",
    "__version__",
]
