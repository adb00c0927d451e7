"""JSON as strict parsers read it: a number that is not finite (an undefined settling time, a
cost that overflowed) is written as null, never as ``NaN`` or ``Infinity``; numpy scalars and
arrays as plain numbers and lists."""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["dumps", "finite_or_null"]


def finite_or_null(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None, numpy values made plain."""
    if hasattr(value, "tolist") and not isinstance(value, str):  # numpy scalars and arrays
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: finite_or_null(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_null(item) for item in value]
    return value


def dumps(value: Any, **options: Any) -> str:
    """:func:`json.dumps` of :func:`finite_or_null` (``allow_nan=False``: nothing slips by)."""
    return json.dumps(finite_or_null(value), allow_nan=False, **options)
