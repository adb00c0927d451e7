"""Numbers and arrays as C text: every constant to the last bit."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path
from typing import Any

__all__ = ["c_array", "c_number", "fragment"]

LOOP_C = Path(__file__).with_name("csrc") / "loop"
"""The loop's C that is the same in every export it appears in, pasted into upright_loop.c."""


@cache
def fragment(name: str) -> str:
    """The checked-in C ``csrc/loop/name``, as pasted into an exported upright_loop.c."""
    return (LOOP_C / name).read_text()


def c_number(value: float) -> str:
    """A constant, to the last bit (repr round-trips), in C syntax."""
    if math.isinf(value):
        return "UP_INF" if value > 0 else "(-UP_INF)"
    text = repr(float(value))
    return text if ("e" in text or "." in text) else text + ".0"


def c_array(name: str, values: Any, comment: str) -> str:
    flat = [c_number(v) for row in values for v in (row if isinstance(row, list) else [row])]
    rows = [", ".join(flat[i:i + 4]) for i in range(0, len(flat), 4)]
    body = ",\n    ".join(rows)
    return f"/* {comment} */\nstatic const up_real {name}[{len(flat)}] = {{\n    {body}\n}};\n"
