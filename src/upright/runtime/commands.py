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
from typing import Any

import numpy as np

from upright._checks import FloatArray, positive
from upright.control.reference import STOP, ScriptCommands
from upright.errors import ParameterError

__all__ = ["KeyboardCommands", "ScriptCommands", "UdpCommands", "parse_command", "parse_gains"]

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
        self.gains: tuple[FloatArray, float] | None = None  # (K, ramp s), not yet taken
        self._unread: tuple[tuple[float, float] | None, int] = (None, 0)

    def take_gains(self) -> tuple[FloatArray, float] | None:
        """New gains that came (:func:`parse_gains`), once: None when none came since (the
        port read here too, for a run whose commands do not come from it)."""
        self._drain()
        gains, self.gains = self.gains, None
        return gains

    def __call__(self, t: float) -> tuple[float, float]:
        self._drain()
        newest, valid = self._unread
        self._unread = (None, 0)
        return self._fresh(t, newest, valid)  # every valid datagram counted, not each tick

    def _drain(self) -> None:
        """Read what has come: the newest command kept for the next call (with how many came),
        the newest gains for :meth:`take_gains`, the rest counted in :attr:`rejected`."""
        newest, valid = self._unread
        while True:
            try:
                data = self.socket.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            parsed = parse_command(data)
            if parsed is not None:
                newest, valid = parsed, valid + 1
                continue
            gains = parse_gains(data)
            if gains is None:
                self.rejected += 1
            else:
                self.gains = gains  # the newest; the loop takes it at its next tick
        self._unread = (newest, valid)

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
        speed, yaw_rate = float(values[0]), float(values[1])  # type: ignore[arg-type]  # numbers, checked above
    except Exception:  # a sender controls this: nothing it sends may escape into the tick
        return None
    if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
        return None
    return speed, yaw_rate


MAX_RAMP = 10.0
"""s: the longest transfer a datagram may ask for."""


def parse_gains(data: bytes) -> tuple[FloatArray, float] | None:
    """(K, ramp) of a datagram ``{"gains": [[...], ...], "ramp": 0.5}`` — K a rectangular
    list of finite numbers, ramp the seconds of the bumpless transfer (default 0.5, above 0
    and at most :data:`MAX_RAMP`) — or None. Like :func:`parse_command`, nothing a sender
    puts in it escapes as an exception."""
    try:
        message = json.loads(data.decode("utf-8"))
        if not isinstance(message, dict) or "gains" not in message:
            return None
        rows, ramp = message["gains"], message.get("ramp", 0.5)
        if (not isinstance(rows, list) or not rows or not all(isinstance(r, list) for r in rows)
                or len({len(r) for r in rows}) != 1 or not rows[0]):
            return None
        if not all(isinstance(v, int | float) and not isinstance(v, bool)
                   for r in rows for v in r):
            return None
        if isinstance(ramp, bool) or not isinstance(ramp, int | float):
            return None
        K = np.array(rows, dtype=np.float64)
        ramp = float(ramp)
    except Exception:  # a sender controls this: nothing it sends may escape into the tick
        return None
    if not (np.all(np.isfinite(K)) and math.isfinite(ramp) and 0.0 < ramp <= MAX_RAMP):
        return None
    return K, ramp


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
