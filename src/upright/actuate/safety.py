"""The safety layer around the controller.

:class:`Safety` is what trusted balancing stacks wrap around the controller: a tilt cut-off
(|θ̂| above a limit for a hold time → motors off, latched until the robot has been held near
upright for a re-arm time), a low-battery cut-off, and a non-finite-command cut-off; each trip is
recorded with its time and reason, and the controller is reset while disabled (no windup).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.interfaces import BelievesInput, Bounds, Controller, ReadsBattery

__all__ = ["Safety", "SafetyEvent"]


@dataclass
class SafetyEvent:
    """A trip or a re-arm: when (s), what, and why."""

    time: float
    kind: str
    reason: str


class Safety:
    """Motors off when the robot is down, the battery is flat or the command is not a number.

    Parameters
    ----------
    inner : Controller
        The controller it guards.
    tilt_cutoff : float
        |θ̂| (rad) above which, held for ``hold_time`` (s), the motors go off and stay off.
    rearm_tilt, rearm_time : float
        Re-armed once |θ̂| ≤ rearm_tilt (rad) for rearm_time (s).
    low_battery : float
        Motors off below this battery voltage (V; 0: no check); :meth:`measure` reads it.
    """

    def __init__(self, inner: Controller, *, tilt_cutoff: float = math.radians(45.0),
                 hold_time: float = 0.05, rearm_tilt: float = math.radians(5.0),
                 rearm_time: float = 1.0, low_battery: float = 0.0) -> None:
        self.inner = inner
        self.tilt_cutoff = positive("tilt_cutoff", tilt_cutoff, "rad")
        self.hold_time = nonnegative("hold_time", hold_time, "s")
        self.rearm_tilt = positive("rearm_tilt", rearm_tilt, "rad")
        self.rearm_time = nonnegative("rearm_time", rearm_time, "s")
        self.low_battery = nonnegative("low_battery", low_battery, "V")
        self.battery_voltage = math.inf
        self.reset()

    def reset(self) -> None:
        """Armed, no history."""
        self.inner.reset()
        self.tripped = False
        self.events: list[SafetyEvent] = []
        self._t = 0.0
        self._over = 0.0
        self._calm = 0.0

    def measure(self, battery_voltage: float) -> None:
        """A battery-voltage reading (V), passed on to a guarded PWM mapper."""
        self.battery_voltage = float(battery_voltage)
        if isinstance(self.inner, ReadsBattery):
            self.inner.measure(battery_voltage)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds) -> FloatArray:
        """The inner command, or zero while tripped."""
        t = self._t
        self._t += dt
        tilt = abs(float(np.asarray(x_hat).reshape(-1)[2]))
        if self.tripped:
            self.inner.reset()  # no integrator winds up while the motors are off
            self._calm = self._calm + dt if tilt <= self.rearm_tilt else 0.0
            if self._calm >= self.rearm_time and self.battery_voltage >= self.low_battery:
                self.tripped = False
                self.events.append(SafetyEvent(t, "rearm", "held near upright"))
            return np.zeros((1, 1))
        self._over = self._over + dt if tilt > self.tilt_cutoff else 0.0
        if self._over > self.hold_time:
            return self._trip(t, f"tilt {math.degrees(tilt):.1f}° above the cut-off "
                                 f"{math.degrees(self.tilt_cutoff):.1f}° for "
                                 f"{1e3 * self._over:.0f} ms")
        if self.battery_voltage < self.low_battery:
            return self._trip(t, f"battery {self.battery_voltage:.2f} V below "
                                 f"{self.low_battery:.2f} V")
        u = np.asarray(self.inner.step(x_hat, dt, bounds), dtype=np.float64)
        if not np.all(np.isfinite(u)):
            return self._trip(t, "the controller's command was not finite")
        return u

    def _trip(self, t: float, reason: str) -> FloatArray:
        self.tripped = True
        self._calm = 0.0
        self.inner.reset()
        self.events.append(SafetyEvent(t, "trip", reason))
        return np.zeros((1, 1))

    def expected_input(self, duty: float) -> float:
        """What the guarded mapper expects (zero while tripped)."""
        if self.tripped:
            return 0.0
        if isinstance(self.inner, BelievesInput):
            return float(self.inner.expected_input(duty))
        return float(duty)
