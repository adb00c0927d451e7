"""New gains while a loop runs (``upright run --udp``'s ``{"gains": K, "ramp": s}``): a
bumpless transfer, each tick's gains a ``1/ticks`` step from where they were to the new ones,
and the block of a controller stack that takes them."""

from __future__ import annotations

from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.errors import ParameterError

__all__ = ["GainRamp", "retunable"]


class GainRamp:
    """Gains on their way from ``start`` to ``target`` over ``ticks`` ticks: :meth:`step`
    gives tick j's, start + (j / ticks)(target − start), then target (the exported C's
    ``up_retune`` steps the same way)."""

    def __init__(self, start: Any, target: FloatArray, ticks: int) -> None:
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
            raise ParameterError("ticks", ticks, "an integer >= 1")
        self.start = np.array(start, dtype=np.float64)
        self.target = np.array(target, dtype=np.float64)
        self.ticks, self.done = ticks, 0

    def step(self) -> tuple[FloatArray, bool]:
        """This tick's gains, and whether they are the target (the ramp over)."""
        self.done += 1
        if self.done >= self.ticks:
            return self.target, True
        return self.start + (self.done / self.ticks) * (self.target - self.start), False


def retunable(controller: Any) -> Any:
    """The block of a controller stack that takes new gains (the first with a ``retune``,
    under the safety layer and the PWM mapper), or None."""
    block = controller
    while block is not None and not hasattr(block, "retune"):
        block = getattr(block, "inner", None)
    return block
