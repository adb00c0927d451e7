"""Where the turning robot's commands come from: a script, JSON over UDP, the keyboard.

Each source is a reference for the runtime (``Runtime(..., reference=source)``): it is called
at each tick with the run's time t and returns the command (speed m/s, yaw rate rad/s). The
live ones (UDP, keyboard) read whatever has arrived since the last tick without waiting, and
hold a **timeout**: with no command for ``timeout`` seconds the command is (0, 0) — the robot
stops where it is and keeps balancing. A malformed packet or key is counted and ignored: what
a person or a phone sends can never stop the loop.

- :class:`ScriptCommands` — rows of (time, speed, yaw rate), each held until the next
  (:meth:`ScriptCommands.square` drives a square, :meth:`ScriptCommands.waypoints` to points
  on the floor).
- :class:`UdpCommands` — datagrams ``{"speed": 0.3, "yaw_rate": 0.5}`` on a local port, the
  bridge a phone or gamepad app talks to.
- :class:`KeyboardCommands` — arrow keys from a terminal: ↑/↓ add or take ``speed_step`` of
  speed, ←/→ ``yaw_step`` of yaw rate (left is positive), space stops.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from upright._checks import positive
from upright._lines import numbered_lines
from upright.errors import ParameterError

__all__ = ["KeyboardCommands", "ScriptCommands", "UdpCommands"]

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


class _Live:
    """What the live sources share: the last command, when it came, the timeout."""

    def __init__(self, timeout: float) -> None:
        self.timeout = positive("timeout", timeout, "s")
        self.command = STOP
        self.at = -math.inf  # the run time the last command came at
        self.received = 0
        self.rejected = 0
        self.timed_out = False

    def _fresh(self, t: float, command: tuple[float, float] | None, count: int = 1
               ) -> tuple[float, float]:
        """The command now: ``command`` (the newest of ``count`` that came since the last
        tick), else the last one until it times out."""
        if command is not None:
            self.command, self.at = command, t
            self.received += count
        self.timed_out = t - self.at > self.timeout
        return STOP if self.timed_out else self.command


class UdpCommands(_Live):
    """JSON commands over UDP on ``host``:``port`` (``port=0``: one the system picks, read it
    from :attr:`port`). A datagram is an object with ``speed`` (m/s) and ``yaw_rate``
    (rad/s), finite numbers; anything else is counted in :attr:`rejected`. The newest valid
    datagram since the last tick is the command."""

    def __init__(self, port: int = 0, *, host: str = "127.0.0.1", timeout: float = 0.5) -> None:
        super().__init__(timeout)
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ParameterError("port", port, "a UDP port number 0–65535")
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.socket.bind((host, port))
        except OSError as error:
            self.socket.close()
            raise ParameterError("port", port, f"a port this process can listen on "
                                 f"({error.strerror or error})") from None
        self.socket.setblocking(False)
        self.port: int = self.socket.getsockname()[1]

    def __call__(self, t: float) -> tuple[float, float]:
        newest, valid = None, 0
        while True:
            try:
                data = self.socket.recv(4096)
            except (BlockingIOError, InterruptedError):
                break
            parsed = parse_command(data)
            if parsed is None:
                self.rejected += 1
            else:
                newest, valid = parsed, valid + 1
        return self._fresh(t, newest, valid)  # every valid datagram counted, not each tick

    def close(self) -> None:
        """Stop listening."""
        self.socket.close()


def parse_command(data: bytes) -> tuple[float, float] | None:
    """(speed, yaw_rate) of a JSON datagram — an object whose ``speed`` and ``yaw_rate`` are
    JSON numbers, finite as floats — or None if it is not one. Whatever a sender puts in a
    datagram ends here as None, never as an exception in the loop's tick: JSON nested thousands
    deep (RecursionError), an integer of 400 digits (OverflowError as a float), booleans
    (``true`` is no speed) and numbers written as strings are refused too."""
    try:
        message = json.loads(data.decode("utf-8"))
        if not isinstance(message, dict):
            return None
        values = (message.get("speed"), message.get("yaw_rate"))
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            return None
        speed, yaw_rate = float(values[0]), float(values[1])  # type: ignore[arg-type]
    except Exception:  # a sender controls this: nothing it sends may escape into the tick
        return None
    if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
        return None
    return speed, yaw_rate


ARROWS = {b"\x1b[A": (1, 0), b"\x1b[B": (-1, 0), b"\x1b[D": (0, 1), b"\x1b[C": (0, -1)}
"""The terminal's arrow keys (ANSI): up, down, left, right, as (speed, yaw) steps."""


class KeyboardCommands(_Live):
    """Arrow keys from the terminal on file descriptor ``fd`` (the module docstring). A
    terminal is put in cbreak mode (keys arrive as typed, not echoed) until :meth:`close`.
    Each key is a command, so the timeout is a dead man's handle: no key for ``timeout``
    seconds stops the robot (and resets the command to zero)."""

    def __init__(self, fd: int, *, speed_step: float = 0.1, yaw_step: float = 0.5,
                 max_speed: float = 1.0, max_yaw_rate: float = 3.0,
                 timeout: float = 5.0) -> None:
        super().__init__(timeout)
        self.fd = fd
        self.speed_step = positive("speed_step", speed_step, "m/s")
        self.yaw_step = positive("yaw_step", yaw_step, "rad/s")
        self.max_speed = positive("max_speed", max_speed, "m/s")
        self.max_yaw_rate = positive("max_yaw_rate", max_yaw_rate, "rad/s")
        self._pending = b""
        self._saved: Any = None
        self._blocking: bool | None = None
        if os.isatty(fd):
            import termios
            import tty

            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        self._blocking = os.get_blocking(fd)  # restored by close: the shell gets it back as it was
        os.set_blocking(fd, False)

    def __call__(self, t: float) -> tuple[float, float]:
        try:
            self._pending += os.read(self.fd, 1024)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:  # the terminal went away: no more commands, the timeout stops it
            pass
        current = STOP if self.timed_out else self.command  # after a timeout, from zero
        command = None
        while self._pending:
            key, self._pending = self._next_key(self._pending)
            if key is None:
                break
            step = self._apply(key, current)
            if step is None:
                self.rejected += 1
            else:
                current = command = step
        return self._fresh(t, command)

    @staticmethod
    def _next_key(data: bytes) -> tuple[bytes | None, bytes]:
        if data.startswith(b"\x1b"):
            if len(data) < 3:
                return None, data  # the rest of an escape sequence is still to come
            return data[:3], data[3:]
        return data[:1], data[1:]

    def _apply(self, key: bytes, current: tuple[float, float]) -> tuple[float, float] | None:
        v, w = current
        if key == b" ":
            return STOP
        if key not in ARROWS:
            return None
        dv, dw = ARROWS[key]
        v = min(max(v + dv * self.speed_step, -self.max_speed), self.max_speed)
        w = min(max(w + dw * self.yaw_step, -self.max_yaw_rate), self.max_yaw_rate)
        return round(v, 12), round(w, 12)

    def close(self) -> None:
        """Give the terminal back as it was."""
        if self._blocking is not None:
            with contextlib.suppress(OSError):  # the terminal went away: nothing to restore
                os.set_blocking(self.fd, self._blocking)
            self._blocking = None
        if self._saved is not None:
            import termios

            with contextlib.suppress(termios.error, OSError):  # the terminal went away
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
            self._saved = None
