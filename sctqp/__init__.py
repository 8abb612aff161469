"""sctqp: shared control skills for assistive robot arms.

Learn a Kernelized Movement Primitive from end-effector demonstrations, derive a Generalized Cylinder from it,
and enforce that cylinder every control tick as a convex QP on joint velocities.
"""

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
import warnings
from collections.abc import Callable, Iterable

from sctqp.errors import (
    CorrectionStateError,
    InvalidDemonstrationError,
    InvalidFileError,
    InvalidParameterError,
    ModelLoadError,
    SctqpError,
    SimulationError,
)

__version__ = "0.1.0"

__all__ = [
    "CorrectionStateError",
    "InvalidDemonstrationError",
    "InvalidFileError",
    "InvalidParameterError",
    "ModelLoadError",
    "SctqpError",
    "SimulationError",
    "__version__",
]

#: Modules that moved, by their old name: importing the old name warns (DeprecationWarning) and gives the
#: new module. Kept for one release.
MOVED_MODULES = {
    "sctqp.skill": "sctqp.skills",
    "sctqp.skill_io": "sctqp.skills.files",
    "sctqp.template": "sctqp.templates",
    "sctqp.template_io": "sctqp.templates.files",
    "sctqp.supervisors": "sctqp.templates.supervisors",
    "sctqp.study.view": "sctqp.trials.view",
    "sctqp.study.autonomous": "sctqp.trials.reference",
    "sctqp.study.correction_by_driving": "sctqp.trials.corrections",
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old names of :data:`MOVED_MODULES` and loads them as the new modules, with a warning."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        new = MOVED_MODULES[spec.name]
        warnings.warn(
            f"{spec.name} is deprecated and will be removed in the next release; import {new}",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(new)

    def exec_module(self, module: types.ModuleType) -> None:
        """Nothing to run: the new module is already loaded."""


if not any(isinstance(finder, _MovedModuleFinder) for finder in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())


def moved_attributes(old: str, new: str, names: Iterable[str]) -> Callable[[str], object]:
    """A module ``__getattr__`` for module ``old`` whose ``names`` moved to module ``new``: reading one warns
    (DeprecationWarning, for one release) and gives the new module's object."""
    moved = frozenset(names)

    def __getattr__(name: str) -> object:
        if name not in moved:
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        warnings.warn(
            f"{old}.{name} is deprecated and will be removed in the next release; use {new}.{name}",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(new), name)

    return __getattr__
