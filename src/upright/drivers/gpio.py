"""Quadrature encoders and a dual H-bridge on GPIO, through gpiozero (the ``hardware`` extra).

The H-bridge is the common TB6612FNG / L298N wiring: per motor a forward and a backward
direction pin and a PWM pin; duty d > 0 drives forward (the robot rolls towards +x), both
direction pins low is coast (what :meth:`HBridge.stop` sets).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from typing import Any

from upright.drivers._extras import require

__all__ = ["HBridge", "QuadratureEncoder"]


TRANSITIONS = {(0b00, 0b01): -1, (0b01, 0b11): -1, (0b11, 0b10): -1, (0b10, 0b00): -1,
               (0b00, 0b10): 1, (0b10, 0b11): 1, (0b11, 0b01): 1, (0b01, 0b00): 1}
"""(previous, new) state (A << 1 | B) → the step: +1 with A leading B. Every edge of both
channels counts (4 a quadrature cycle: the ``counts_per_rev`` convention, Pololu's 48 a motor
turn for its 12-line encoder); a jump over a state (two edges between two reads) counts none."""


class QuadratureEncoder:
    """A wheel's encoder on pins (A, B), decoded on all four edges of a cycle: its angle (rad)
    from ``counts_per_rev`` (counts a wheel turn at that decoding); ``sign`` = −1 for the
    mirrored wheel."""

    decoding = 4
    """Edges a quadrature cycle counts."""

    def __init__(self, pins: Sequence[int], counts_per_rev: float, sign: float = 1.0) -> None:
        gpiozero = require("gpiozero", "quadrature encoder")
        self._a: Any = gpiozero.DigitalInputDevice(pins[0], pull_up=True)
        self._b: Any = gpiozero.DigitalInputDevice(pins[1], pull_up=True)
        self._lock = threading.Lock()
        self.steps = 0
        self._state = int(bool(self._a.value)) << 1 | int(bool(self._b.value))
        # each edge sets its channel's level as the edge says (not as the pin reads when the
        # callback runs, which may be after the next edge): no edge lost to a late callback
        self._a.when_activated = lambda *_: self._edge(0b10, 0b10)
        self._a.when_deactivated = lambda *_: self._edge(0b10, 0)
        self._b.when_activated = lambda *_: self._edge(0b01, 0b01)
        self._b.when_deactivated = lambda *_: self._edge(0b01, 0)
        self.radians_per_count = 2.0 * math.pi / counts_per_rev
        self.sign = sign

    def _edge(self, channel: int, level: int) -> None:
        with self._lock:
            state = (self._state & ~channel) | level
            self.steps += TRANSITIONS.get((self._state, state), 0)
            self._state = state

    def angle(self) -> float:
        """The wheel's angle since start-up (rad)."""
        with self._lock:
            steps = self.steps
        return float(self.sign * steps * self.radians_per_count)


class HBridge:
    """Both wheels' motors driven with one duty, or each with its own (``write_each``: the
    robot that turns); ``signs`` for mirrored mounting."""

    def __init__(self, motors: Sequence[Sequence[int]], frequency: float = 20000.0,
                 signs: Sequence[float] = (1.0, -1.0)) -> None:
        gpiozero = require("gpiozero", "H-bridge motor")
        self._pins = [(gpiozero.DigitalOutputDevice(forward),
                       gpiozero.DigitalOutputDevice(backward),
                       gpiozero.PWMOutputDevice(pwm, frequency=frequency))
                      for forward, backward, pwm in motors]
        self.signs = list(signs)

    def write(self, duty: float) -> None:
        """Drive every motor at ``duty`` (clipped to [−1, 1])."""
        duty = min(max(duty, -1.0), 1.0)
        for (forward, backward, pwm), sign in zip(self._pins, self.signs, strict=True):
            d = sign * duty
            forward.value, backward.value = d > 0, d < 0
            pwm.value = abs(d)

    def write_each(self, duties: Sequence[float]) -> None:
        """Drive each motor at its own duty, in the order the motors were given (each
        clipped to [−1, 1], each with its sign)."""
        for (forward, backward, pwm), sign, duty in zip(self._pins, self.signs, duties,
                                                         strict=True):
            d = sign * min(max(duty, -1.0), 1.0)
            forward.value, backward.value = d > 0, d < 0
            pwm.value = abs(d)

    def stop(self) -> None:
        """Coast: PWM off and both direction pins low."""
        for forward, backward, pwm in self._pins:
            pwm.value = 0.0
            forward.value = backward.value = False
