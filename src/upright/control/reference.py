"""The turning robot's scripted commands: rows of (time, speed, yaw rate), each held until the
next — a reference r_k the controller is given at each tick (``Runtime(..., reference=...)``,
``simulate(..., reference=...)``). :meth:`ScriptCommands.square` drives a square,
:meth:`ScriptCommands.waypoints` to points on the floor.

Here, beside the controllers, because the config builds them and the simulator runs them; the
live sources (UDP, the keyboard) are the runtime's (:mod:`upright.runtime.commands`, which
also gives these under their old path)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from upright._checks import positive
from upright._lines import numbered_lines
from upright.errors import ParameterError

__all__ = ["MAX_ROWS", "STOP", "ScriptCommands"]

STOP = (0.0, 0.0)
MAX_ROWS = 1_000_000
"""Rows a command script may hold (a row a tick at 200 Hz for 83 minutes)."""


class ScriptCommands:
    """Commands from a script: ``rows`` of (time s, speed m/s, yaw rate rad/s), times
    increasing; each row holds from its time until the next, the last until the end; before
    the first, (0, 0)."""

    def __init__(self, rows: Sequence[Sequence[float]]) -> None:
        try:
            table = np.array(rows, dtype=np.float64)
        except (TypeError, ValueError):  # not numbers, or ragged
            raise ParameterError("rows", rows, "rows of (time, speed, yaw_rate)") from None
        if table.ndim != 2 or table.shape[1] != 3 or table.shape[0] < 1:
            raise ParameterError("rows", rows, "rows of (time, speed, yaw_rate)")
        if not np.all(np.isfinite(table)):
            raise ParameterError("rows", rows, "finite numbers")
        if np.any(np.diff(table[:, 0]) <= 0) or table[0, 0] < 0:
            raise ParameterError("rows", table[:, 0].tolist(), "times >= 0, increasing")
        self.table = table

    @classmethod
    def from_csv(cls, path: str | Path) -> ScriptCommands:
        """Rows from a CSV file of ``time,speed,yaw_rate`` (s, m/s, rad/s); a first line that
        is not numbers is a header; errors name the file and the line. At most
        :data:`MAX_ROWS` rows, lines of at most 4,096 characters (read as the file streams:
        ``/dev/zero`` is refused at its first line)."""
        rows: list[list[float]] = []
        for number, line in numbered_lines(path, max_lines=MAX_ROWS + 1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = [cell.strip() for cell in line.split(",")]
            try:
                values = [float(cell) for cell in cells]
            except ValueError:
                if not rows and number == 1:
                    continue  # a header
                raise ParameterError(f"{path}: line {number}", line,
                                     "three numbers: time, speed, yaw_rate") from None
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise ParameterError(f"{path}: line {number}", line,
                                     "three finite numbers: time, speed, yaw_rate")
            rows.append(values)
        if not rows:
            raise ParameterError("commands", str(path), "at least one row of time, speed, "
                                 "yaw_rate")
        try:
            return cls(rows)
        except ParameterError as error:
            raise ParameterError(f"{path}: {error.field}", error.value, error.expected) from None

    @classmethod
    def waypoints(cls, points: Sequence[Sequence[float]], speed: float | Sequence[float] = 0.3,
                  yaw_rate: float | Sequence[float] = math.pi / 4, start: float = 0.5,
                  pause: float = 0.5, *, limits: Any = None, half_track: float | None = None
                  ) -> ScriptCommands:
        """From the origin, facing +X, to each (X, Y) in turn (m): a turn on the spot at
        ``yaw_rate`` to face it (the shorter way; rad/s, one a leg or one for all), then
        straight at ``speed`` (m/s; one a leg, or one for all), with ``pause`` s still after
        each; it starts at ``start``. The plan is the commands alone: the robot's own position
        loop keeps it on them.

        ``limits`` (the drive's :class:`~upright.control.drive.DriveLimits`) and the robot's
        ``half_track`` (m): the plan is timed at the speed and yaw rate the drive will let the
        robot reach — at most ``max_speed`` and ``max_yaw_rate``, and a turn on the spot at
        most ``max_speed / half_track`` (its wheels' rim speed) — so each turn and each leg
        is the angle and the distance asked (a 90° turn at yaw_rate 5 timed at 5 rad/s but
        driven at the limit's 3 came out 54°, and every later leg went the wrong way)."""
        table = np.array(points, dtype=np.float64)
        if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 1:
            raise ParameterError("points", points, "one or more (X, Y) points (m)")
        if not np.all(np.isfinite(table)):
            raise ParameterError("points", points, "finite coordinates (m)")
        speeds = _per_leg("speed", speed, table.shape[0], "one speed (m/s)", "m/s")
        rates = _per_leg("yaw_rate", yaw_rate, table.shape[0], "one yaw rate (rad/s)", "rad/s")
        if limits is not None:
            top = float(limits.max_speed)
            speeds = np.minimum(speeds, top)
            spin = top / positive("half_track", half_track, "m") if half_track else math.inf
            rates = np.minimum(rates, min(float(limits.max_yaw_rate), spin))
        rows, t = [[0.0, 0.0, 0.0]], positive("start", start, "s")
        here, heading = np.zeros(2), 0.0
        for point, v, rate in zip(table, speeds, rates, strict=True):
            yaw_rate = float(rate)
            step = point - here
            distance = float(np.hypot(*step))
            if distance < 1e-9:
                continue  # already there
            turn = math.remainder(math.atan2(step[1], step[0]) - heading, 2 * math.pi)
            if abs(turn) > 1e-9:
                rows.append([t, 0.0, math.copysign(yaw_rate, turn)])
                t += abs(turn) / yaw_rate
                rows.append([t, 0.0, 0.0])
                t += pause
            rows.append([t, float(v), 0.0])
            t += distance / float(v)
            rows.append([t, 0.0, 0.0])
            t += pause
            here, heading = point, heading + turn
        return cls(rows)

    @classmethod
    def square(cls, side: float = 1.0, speed: float = 0.3, yaw_rate: float = math.pi / 4,
               start: float = 0.5, pause: float = 0.5) -> ScriptCommands:
        """Four straights of ``side`` metres at ``speed``, each followed by a 90° turn on the
        spot at ``yaw_rate`` (left), with ``pause`` s still between; it starts at ``start``."""
        side = positive("side", side, "m")
        speed = positive("speed", speed, "m/s")
        yaw_rate = positive("yaw_rate", yaw_rate, "rad/s")
        rows, t = [[0.0, 0.0, 0.0]], positive("start", start, "s")
        for _ in range(4):
            rows.append([t, speed, 0.0])
            t += side / speed
            rows.append([t, 0.0, 0.0])
            t += pause
            rows.append([t, 0.0, yaw_rate])
            t += (math.pi / 2) / yaw_rate
            rows.append([t, 0.0, 0.0])
            t += pause
        return cls(rows)

    @property
    def duration(self) -> float:
        """The time of the last row (s)."""
        return float(self.table[-1, 0])

    def __call__(self, t: float) -> tuple[float, float]:
        i = int(np.searchsorted(self.table[:, 0], t, side="right")) - 1
        if i < 0:
            return STOP
        return float(self.table[i, 1]), float(self.table[i, 2])


def _per_leg(name: str, value: float | Sequence[float], legs: int, one: str, unit: str
             ) -> Any:
    """``value`` (one for all, or one a leg) as one positive number a leg, errors naming
    ``name`` or ``name[leg]``."""
    try:
        each = np.broadcast_to(np.asarray(value, dtype=np.float64), (legs,))
    except ValueError:
        raise ParameterError(name, value, f"{one}, or one a leg") from None
    for leg, v in enumerate(each):
        positive(f"{name}[{leg}]" if np.ndim(value) else name, float(v), unit)
    return each
