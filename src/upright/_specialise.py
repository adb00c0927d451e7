"""A function copied with some of its globals replaced, under its own name: how the compiled
engine makes a kernel per plant kind and drive law (the kinds constants in its copy, so its
hot loop has no branch on them) and how it compiles a plain function with the compiled
versions of what it calls. Numba's on-disk cache tells compiled functions apart by name and
line, so each copy that differs must have a name of its own."""

from __future__ import annotations

import types
from typing import Any

__all__ = ["specialised"]


def specialised(function: Any, name: str, **globals_: Any) -> Any:
    """``function`` with these globals, named ``name`` (its module kept)."""
    copy = types.FunctionType(function.__code__, {**function.__globals__, **globals_}, name,
                              function.__defaults__, function.__closure__)
    copy.__qualname__ = name
    copy.__module__ = function.__module__
    return copy
