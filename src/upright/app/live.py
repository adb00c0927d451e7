"""The live status line of ``upright run --teleop`` / ``--udp``: the command, the robot's speed
and tilt, the battery, the run's time and the dead man's handle counting down, redrawn a few
times a second by a thread of its own at the ordinary priority (the loop's thread runs under
SCHED_FIFO; this one only reads what the loop's last tick left in ``Runtime.latest``)."""

from __future__ import annotations

import math
import sys
import threading
from typing import Any, TextIO

__all__ = ["RedrawnLine", "StatusLine", "status_line", "write_quietly"]


def write_quietly(stream: TextIO, text: str) -> bool:
    """Write and flush ``text``; False when the stream went away (a closed terminal)."""
    try:
        stream.write(text)
        stream.flush()
    except (OSError, ValueError):
        return False
    return True


def status_line(t: float, x_hat: Any, voltage: float | None, source: Any,
                key: str = "key") -> str:
    """One line: time, command, speed, tilt, battery and what the timeout will do.

    ``source`` is a live command source (its ``command``, ``at``, ``timeout``, ``timed_out``);
    ``key`` names what the timeout waits for ("key" at the keyboard, "datagram" over UDP)."""
    speed, tilt = float(x_hat[1]), math.degrees(float(x_hat[2]))
    parts = [f"t {t:6.1f} s"]
    if source.timed_out:
        parts.append("command 0 (stopped)")
    else:
        v, w = source.command
        parts.append(f"command {v:+.2f} m/s {w:+.2f} rad/s")
    parts += [f"speed {speed:+.2f} m/s", f"tilt {tilt:+.1f}°"]
    if voltage is not None and math.isfinite(voltage):
        parts.append(f"battery {voltage:.1f} V")
    if not math.isfinite(source.at):
        parts.append(f"waiting for the first {key}")
    elif source.timed_out:
        parts.append(f"no {key} for {source.timeout:g} s: stopped, send one to drive")
    else:
        left = max(0.0, source.timeout - (t - source.at))
        parts.append(f"stops in {left:.1f} s without a {key}")
    return " │ ".join(parts)


class RedrawnLine:
    """A line that a thread of its own redraws while inside: in place on a terminal every
    ``every`` s, else as a new line every ``every_pipe`` s (a pipe or a log keeps a readable
    record). :meth:`line` gives the text, or None when there is nothing to say now; ``done``
    ends a terminal's line when something was drawn; a stream gone stops the drawing, never
    what runs beside it."""

    done = "\n"

    def __init__(self, stream: TextIO | None, every: float, every_pipe: float,
                 name: str) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.every = every if self.tty else every_pipe
        self.lines = 0  # drawn so far
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._draw, name=name, daemon=True)

    def line(self) -> str | None:
        raise NotImplementedError

    def __enter__(self) -> RedrawnLine:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.tty and self.lines:
            write_quietly(self.stream, self.done)

    def _draw(self) -> None:
        while not self._stop.wait(self.every):
            text = self.line()
            if text is None:
                continue
            if not write_quietly(self.stream, f"\r\x1b[K{text}" if self.tty else f"{text}\n"):
                return  # the terminal went away: what runs goes on without it
            self.lines += 1


class StatusLine(RedrawnLine):
    """Redraw :func:`status_line` while inside: in place on a terminal (``every`` seconds),
    else one line a second."""

    def __init__(self, runtime: Any, source: Any, key: str, stream: TextIO | None = None,
                 every: float = 0.25) -> None:
        super().__init__(stream, every, 1.0, "upright-status")
        self.runtime, self.source, self.key = runtime, source, key

    def line(self) -> str | None:
        latest = self.runtime.latest
        if latest is None:
            return None
        t, x_hat, voltage = latest
        return status_line(t, x_hat, voltage, self.source, self.key)
