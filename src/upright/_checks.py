"""Small validators shared by the records: each raises :class:`ParameterError` naming the field."""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from upright.errors import ParameterError

FloatArray = NDArray[np.float64]
_Array = TypeVar("_Array", bound=np.ndarray)  # any dtype, any shape


def _as_float(field: str, value: Any, expected: str) -> float:
    if isinstance(value, bool):
        raise ParameterError(field, value, expected)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(field, value, expected) from None
    if not math.isfinite(number):
        raise ParameterError(field, value, expected)
    return number


def positive(field: str, value: Any, unit: str = "") -> float:
    """A finite number > 0."""
    expected = "a finite number > 0" + (f" ({unit})" if unit else "")
    number = _as_float(field, value, expected)
    if number <= 0.0:
        raise ParameterError(field, value, expected)
    return number


def nonnegative(field: str, value: Any, unit: str = "") -> float:
    """A finite number ≥ 0."""
    expected = "a finite number >= 0" + (f" ({unit})" if unit else "")
    number = _as_float(field, value, expected)
    if number < 0.0:
        raise ParameterError(field, value, expected)
    return number


def finite_array(field: str, value: Any, shape: tuple[int, ...] | None = None) -> FloatArray:
    """A read-only float64 copy of ``value``, finite, of ``shape`` when given."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(field, value, "an array of real numbers") from None
    if shape is not None and array.shape != shape:
        raise ParameterError(field, value, f"shape {shape}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ParameterError(field, value, "finite numbers (no inf or nan)")
    array.setflags(write=False)
    return array


def covariance(field: str, value: Any, n: int, *, definite: bool = False) -> FloatArray:
    """A covariance: finite, (n, n), symmetric (to 1e-9 of its largest entry) and positive
    semidefinite (``definite``: positive definite), as a contiguous float64 copy."""
    array = np.ascontiguousarray(finite_array(field, value, (n, n)))
    scale = float(np.max(np.abs(array))) if array.size else 0.0
    if not np.allclose(array, array.T, rtol=0.0, atol=1e-9 * scale):
        raise ParameterError(field, value, "a symmetric matrix")
    smallest = float(np.linalg.eigvalsh(array).min()) if n else 0.0
    if definite and not smallest > 0.0:
        raise ParameterError(field, value, f"a positive definite matrix (its smallest "
                             f"eigenvalue is {smallest:.3g})")
    if smallest < -1e-12 * max(scale, 1.0):
        raise ParameterError(field, value, f"a positive semidefinite matrix (its smallest "
                             f"eigenvalue is {smallest:.3g})")
    return array.copy()


def readonly(array: _Array) -> _Array:
    """Mark ``array`` read-only and return it (for arrays held by frozen records)."""
    array.setflags(write=False)
    return array
