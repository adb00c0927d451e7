"""An open-loop duty script: the identification experiments' command on the robot (the wheels
off the ground under SysId's ramps and steps; no duty while it stands still or swings).

It counts its ticks, as every controller here is told dt and never reads a clock: the k-th
command is the script at t_k = k·dt, linear between its (time, duty) corners and its last
duty after its end.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray
from upright.errors import ParameterError
from upright.interfaces import Bounds

__all__ = ["DutyScript"]


class DutyScript:
    """The duty of ``corners`` (time s, duty) at each tick, the same for every motor."""

    def __init__(self, corners: ArrayLike) -> None:
        table = np.asarray(corners, dtype=np.float64)
        if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 1:
            raise ParameterError("script", table.shape, "rows of (time s, duty)")
        if not np.all(np.isfinite(table)) or np.any(np.diff(table[:, 0]) < 0):
            raise ParameterError("script", "times", "finite corners, times not decreasing")
        if np.any(np.abs(table[:, 1]) > 1.0):
            raise ParameterError("script", "duty", "duties in [-1, 1]")
        self.times, self.duties = table[:, 0].copy(), table[:, 1].copy()
        self.reset()

    @property
    def duration(self) -> float:
        """The script's last corner (s)."""
        return float(self.times[-1])

    def reset(self) -> None:
        """From the script's start."""
        self._k = 0

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """This tick's duty, for each of the bounds' motors."""
        if not (math.isfinite(dt) and dt > 0):
            raise ParameterError("dt", dt, "a period > 0 (s)")
        t = self._k * dt
        self._k += 1
        duty = float(np.interp(t, self.times, self.duties))
        return np.full(np.asarray(bounds.lower).shape, duty)
