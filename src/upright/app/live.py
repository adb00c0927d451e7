"""The live status line of ``upright run --teleop`` / ``--udp``: the command, the robot's speed
and tilt, the battery, the run's time and the dead man's handle counting down, redrawn a few
times a second by a thread of its own at the ordinary priority (the loop's thread runs under
SCHED_FIFO; this one only reads what the loop's last tick left in ``Runtime.latest``)."""

from __future__ import annotations

import math
import sys
import threading
from typing import Any, TextIO

__all__ = ["StatusLine", "status_line", "write_quietly"]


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


class StatusLine:
    """Redraw :func:`status_line` while inside: in place on a terminal (``every`` seconds),
    else one line a second (a pipe or a log file keeps a readable record)."""

    def __init__(self, runtime: Any, source: Any, key: str, stream: TextIO | None = None,
                 every: float = 0.25) -> None:
        self.runtime, self.source, self.key = runtime, source, key
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.every = every if self.tty else 1.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._draw, name="upright-status", daemon=True)
        self.drawn = 0

    def __enter__(self) -> StatusLine:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.tty and self.drawn:
            self._write("\n")

    def _write(self, text: str) -> None:
        if not write_quietly(self.stream, text):  # the terminal went away: the run goes on
            self._stop.set()

    def _draw(self) -> None:
        while not self._stop.wait(self.every):
            latest = self.runtime.latest
            if latest is None:
                continue
            t, x_hat, voltage = latest
            line = status_line(t, x_hat, voltage, self.source, self.key)
            self._write(f"\r\x1b[K{line}" if self.tty else f"{line}\n")
            self.drawn += 1
