"""The runtime's clocks: the machine's monotonic clock, paced by sleeping then spinning, and a
virtual clock that runs as fast as the computer can (for hardware-in-the-loop without hardware
and for tests). A component is told dt and never reads a clock; only the runtime does."""

from __future__ import annotations

import time
from typing import Protocol

from upright._checks import nonnegative

__all__ = ["Clock", "RealClock", "VirtualClock"]


class Clock(Protocol):
    """What the runtime paces itself with (seconds, monotonic)."""

    def now(self) -> float:
        """The time now."""
        ...

    def sleep_until(self, deadline: float) -> None:
        """Return at ``deadline`` (or at once if it has passed)."""
        ...


class RealClock:
    """``time.perf_counter``; waits by sleeping until ``spin`` s before the deadline, then
    spinning (DESIGN.md: sleep alone is late by 0.3–0.4 ms at p99, with multi-ms outliers)."""

    def __init__(self, spin: float = 0.001) -> None:
        self.spin = nonnegative("spin", spin, "s")

    def now(self) -> float:
        """The monotonic time (s)."""
        return time.perf_counter()

    def sleep_until(self, deadline: float) -> None:
        """Sleep, then spin the last ``spin`` seconds."""
        remaining = deadline - time.perf_counter()
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        while time.perf_counter() < deadline:
            pass


class VirtualClock:
    """Time that passes only when the runtime waits: each wait jumps to its deadline."""

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)

    def now(self) -> float:
        """The virtual time (s)."""
        return self._now

    def sleep_until(self, deadline: float) -> None:
        """Jump to the deadline (time never runs backwards)."""
        self._now = max(self._now, deadline)

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` pass, as a slow computation would (for tests of the watchdog)."""
        self._now += nonnegative("seconds", seconds, "s")
