"""The safety layer around the controller.

:class:`Safety` is what trusted balancing stacks wrap around the controller: a tilt cut-off
(|θ̂| above a limit for a hold time → motors off, latched until the robot has been held near
upright for a re-arm time), a low-battery cut-off, and a non-finite-command cut-off; each trip is
recorded with its time and reason, and the controller is reset while disabled (no windup).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.interfaces import BelievesInput, Bounds, Controller, ReadsBattery

__all__ = ["HOLD", "REARM", "RUN", "TRIP_BATTERY", "TRIP_NONFINITE", "TRIP_TILT", "Safety",
           "SafetyEvent", "initial_safety_state", "safety_event", "safety_gate", "safety_trip"]

RUN, HOLD, TRIP_TILT, TRIP_BATTERY, TRIP_NONFINITE, REARM = 0, 1, 2, 3, 4, 5
"""What :func:`safety_gate` decides for a tick: run the inner controller, hold the motors off,
trip (on the tilt, the battery, a non-finite command), or re-arm (still off this tick)."""
SAFETY_STATE = 8
"""ss = [t, time over the cut-off, time calm, tripped, battery V, event time, tilt, over]."""


def initial_safety_state() -> list[float]:
    """ss of :func:`safety_gate` at the start of a run: armed, no battery reading yet."""
    return [0.0, 0.0, 0.0, 0.0, math.inf, 0.0, 0.0, 0.0]


def safety_gate(sp: Any, ss: Any, tilt: float, dt: float) -> int:
    """One tick of the safety layer on floats, before the inner controller: what to do (the
    codes above). sp = [tilt cut-off, hold time, re-arm tilt, re-arm time, low battery];
    ss is updated (and keeps the event's time, tilt and time over the cut-off). Plain float
    code: :class:`Safety` runs it and the compiled engine compiles it."""
    t = ss[0]
    ss[0] = t + dt
    ss[5] = t
    if ss[3] != 0.0:
        ss[2] = ss[2] + dt if tilt <= sp[2] else 0.0
        if ss[2] >= sp[3] and ss[4] >= sp[4]:
            ss[3] = 0.0
            return REARM
        return HOLD
    ss[1] = ss[1] + dt if tilt > sp[0] else 0.0
    ss[6] = tilt
    ss[7] = ss[1]
    if ss[1] > sp[1]:
        return safety_trip(ss, TRIP_TILT)
    if ss[4] < sp[4]:
        return safety_trip(ss, TRIP_BATTERY)
    return RUN


def safety_trip(ss: Any, why: int) -> int:
    """Motors off, latched: the calm time starts again."""
    ss[3] = 1.0
    ss[2] = 0.0
    return why


def safety_event(safety: Safety, gate: int, ss: Any) -> SafetyEvent:
    """The event of a trip or a re-arm, with its reason in words."""
    t = float(ss[5])
    if gate == REARM:
        return SafetyEvent(t, "rearm", "held near upright")
    if gate == TRIP_TILT:
        reason = (f"tilt {math.degrees(ss[6]):.1f}° above the cut-off "
                  f"{math.degrees(safety.tilt_cutoff):.1f}° for {1e3 * ss[7]:.0f} ms")
    elif gate == TRIP_BATTERY:
        reason = f"battery {ss[4]:.2f} V below {safety.low_battery:.2f} V"
    else:
        reason = "the controller's command was not finite"
    return SafetyEvent(t, "trip", reason)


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
        # the Protocol checks once, not every tick (each reads every member of the inner)
        self._believer = inner if isinstance(inner, BelievesInput) else None
        self._reader = inner if isinstance(inner, ReadsBattery) else None
        self.reset()

    def params(self) -> list[float]:
        """sp of :func:`safety_gate`."""
        return [self.tilt_cutoff, self.hold_time, self.rearm_tilt, self.rearm_time,
                self.low_battery]

    def reset(self) -> None:
        """Armed, no history."""
        self.inner.reset()
        self.events: list[SafetyEvent] = []
        self._sp = self.params()
        self._ss = initial_safety_state()

    def restore(self, state: Any) -> None:
        """Take up a run state a compiled engine advanced (:func:`safety_gate`'s layout)."""
        self._ss = [float(v) for v in state]

    @property
    def tripped(self) -> bool:
        """The motors are held off now."""
        return self._ss[3] != 0.0

    @property
    def battery_voltage(self) -> float:
        """The last battery reading (V; inf before the first)."""
        return self._ss[4]

    def measure(self, battery_voltage: float) -> None:
        """A battery-voltage reading (V), passed on to a guarded PWM mapper."""
        self._ss[4] = float(battery_voltage)
        if self._reader is not None:
            self._reader.measure(battery_voltage)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """The inner command (given the reference ``r``, if any), or zero while tripped
        (:func:`safety_gate`)."""
        ss = self._ss
        tilt = abs(float(np.asarray(x_hat).reshape(-1)[2]))
        gate = safety_gate(self._sp, ss, tilt, dt)
        if gate == RUN:
            command = (self.inner.step(x_hat, dt, bounds) if r is None
                       else self.inner.step(x_hat, dt, bounds, r))
            u = np.asarray(command, dtype=np.float64)
            if np.all(np.isfinite(u)):
                return u
            gate = safety_trip(ss, TRIP_NONFINITE)
        self.inner.reset()  # no integrator winds up while the motors are off
        if gate != HOLD:
            self.events.append(safety_event(self, gate, ss))
        m = np.size(bounds.upper)  # every motor off: one zero an input (the turning robot's 2)
        return np.zeros((1, 1)) if m == 1 else np.zeros(m)

    def expected_input(self, duty: Any) -> Any:
        """What the guarded mapper expects (zero while tripped; for the turning robot, a
        torque a wheel)."""
        if np.size(duty) > 1:
            if self.tripped:
                return np.zeros(np.size(duty))
            if self._believer is not None:
                return np.asarray(self._believer.expected_input(duty), dtype=np.float64)
            return np.asarray(duty, dtype=np.float64).reshape(-1)
        if self.tripped:
            return 0.0
        if self._believer is not None:
            return float(self._believer.expected_input(duty))
        return float(duty)
