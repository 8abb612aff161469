"""Boundary checks of the learning API: numbers and arrays of real numbers, ranges, with messages that name
the argument and what is allowed. Every failure is an :class:`~sctqp.errors.InvalidParameterError`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sctqp.errors import InvalidParameterError


def real_array(
    value: Any, name: str, *, shape: tuple[int, ...] | None = None, copy: bool = True
) -> np.ndarray:
    """``value`` as a finite float64 array (of ``shape`` if given); a new array unless ``copy=False``.

    Only real numbers are accepted: strings, booleans, complex numbers, objects and ragged nestings are
    rejected (numpy would parse "1", map True to 1.0 or drop an imaginary part).
    """
    if type(value) is np.ndarray and value.dtype == np.float64:  # the common case, checked cheaply
        out = value.copy() if copy else value
    else:
        try:
            raw = np.asarray(value)
        except (ValueError, TypeError, OverflowError) as exc:
            raise InvalidParameterError(
                f"{name} must be an array of real numbers, got {_describe(value)}"
            ) from exc
        if raw.dtype.kind not in "iuf":
            raise InvalidParameterError(
                f"{name} must hold real numbers (int or float), got dtype {raw.dtype} from {_describe(value)}"
            )
        out = np.array(raw, dtype=np.float64)
    if shape is not None and out.shape != shape:
        raise InvalidParameterError(f"{name} must have shape {shape}, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise InvalidParameterError(f"{name} must be finite (no NaN or inf), got {_describe(value)}")
    return out


def real_number(value: Any, name: str) -> float:
    """``value`` as a finite float (a real scalar, not a bool or string)."""
    if type(value) is float:
        if math.isfinite(value):
            return value
        raise InvalidParameterError(f"{name} must be finite (no NaN or inf), got {value!r}")
    return float(real_array(value, name, shape=()))


def positive_number(value: Any, name: str, *, maximum: float = math.inf, unit: str = "") -> float:
    """A finite number in (0, maximum]."""
    suffix = f" ({unit})" if unit else ""
    allowed = f"in (0, {maximum:g}]" if math.isfinite(maximum) else "> 0"
    try:
        v = real_number(value, name)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"{exc}; {name} must be a finite number {allowed}{suffix}") from None
    if not (0.0 < v <= maximum):
        raise InvalidParameterError(f"{name} must be a finite number {allowed}{suffix}, got {value!r}")
    return v


def bounded_number(value: Any, name: str, *, minimum: float, maximum: float, unit: str = "") -> float:
    """A finite number in [minimum, maximum] (both finite, 0 < minimum); the message names the range."""
    suffix = f" ({unit})" if unit else ""
    allowed = f"a finite number in [{minimum:g}, {maximum:g}]{suffix}"
    try:
        v = real_number(value, name)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"{exc}; {name} must be {allowed}") from None
    if not (minimum <= v <= maximum):
        raise InvalidParameterError(f"{name} must be {allowed}, got {value!r}")
    return v


def unit_phase(value: Any, name: str) -> float:
    """A phase in [0, 1]."""
    try:
        v = real_number(value, name)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"{exc}; {name} must be a phase in [0, 1]") from None
    if not 0.0 <= v <= 1.0:
        raise InvalidParameterError(f"{name} must be a phase in [0, 1], got {value!r}")
    return v


def integer(value: Any, name: str, *, minimum: int, maximum: int) -> int:
    """An integer (int, numpy integer or integral float; not a bool) in [minimum, maximum]."""
    integral = isinstance(value, int | np.integer) or (
        isinstance(value, float | np.floating) and math.isfinite(value) and float(value).is_integer()
    )
    if isinstance(value, bool | np.bool_) or not integral:
        raise InvalidParameterError(
            f"{name} must be an integer in [{minimum}, {maximum}], got {_describe(value)}"
        )
    if not minimum <= int(value) <= maximum:
        raise InvalidParameterError(f"{name} must be an integer in [{minimum}, {maximum}], got {value!r}")
    return int(value)


def _describe(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"
