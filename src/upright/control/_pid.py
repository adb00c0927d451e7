"""The PID's and the cascade's arithmetic, once: plain float code that Python runs as it is and
the compiled engine compiles (numba), so that both give the same bits
(:class:`~upright.control.controllers.PID` and
:class:`~upright.control.controllers.CascadePID` keep their parameters and state in these
layouts)."""

from __future__ import annotations

from typing import Any

__all__ = ["PID_PARAMS", "PID_STATE", "cascade_update", "pid_update"]


# -- the PID's arithmetic, once: plain float code that Python runs as it is and the compiled
# engine compiles (numba), so that both give the same bits --------------------------------------
PID_PARAMS = 14
"""p = [kp, ki, kd, setpoint, state_index, rate_index, derivative (0 filtered, 1 measured), T_f,
anti-windup (0 clamping, 1 back-calculation, 2 none), T_t, output lower, upper, integral lower,
upper]."""
PID_STATE = 12
"""s = [I, y_prev, has_prev, rate, e, start pending, start output, P, D, v, I before, u]."""


def pid_update(p: Any, s: Any, y: float, measured_rate: float, setpoint: float, dt: float,
               lower: float, upper: float) -> float:
    """One PID tick on floats (see :class:`PID`): the command, with the run state s updated.

    ``measured_rate`` is used with the measured derivative; ``lower``/``upper`` are the
    actuator's bounds (the PID's own output limits apply too)."""
    e = setpoint - y
    if p[6] == 1.0:
        rate = measured_rate
    elif s[2] == 0.0:
        rate = 0.0
    else:
        T_f = p[7]
        alpha = T_f / (T_f + dt)
        rate = alpha * s[3] + (1.0 - alpha) * (y - s[1]) / dt
    P = p[0] * e
    D = -p[2] * rate
    if s[5] != 0.0:  # a bumpless start: the integrator takes what makes the output s[6]
        s[0] = s[6] - P - D
        s[5] = 0.0
    I = s[0]
    v = P + I + D
    # limits as conditionals (the same choice in Python and compiled, ties included)
    lo = lower if lower > p[10] else p[10]
    hi = upper if upper < p[11] else p[11]
    u = lo if lo > v else v
    u = hi if hi < u else u
    ki = p[1]
    if ki != 0.0:
        if p[8] == 0.0:  # clamping: no integration while saturated and pushing further
            increment = 0.0 if (u != v and e * (v - u) > 0.0) else ki * e * dt
        elif p[8] == 1.0:  # back-calculation
            increment = dt * (ki * e + (u - v) / p[9])
        else:
            increment = ki * e * dt
        integral = I + increment
        integral = p[12] if p[12] > integral else integral
        s[0] = p[13] if p[13] < integral else integral
    s[1] = y
    s[2] = 1.0
    s[3] = rate
    s[4] = e
    s[7] = P
    s[8] = D
    s[9] = v
    s[10] = I
    s[11] = u
    return u


def cascade_update(pi: Any, si: Any, po: Any, so: Any, cs: Any, x: Any, r_outer: float,
                   r_inner: float, dt: float, lower: float, upper: float, max_tilt: float,
                   every: int) -> float:
    """One cascade tick on floats (see :class:`CascadePID`): the outer PID (every ``every``
    ticks, on the reference ``r_outer``) sets the tilt reference cs[1]; the inner PID is
    given cs[1] + ``r_inner``; cs[0] counts ticks."""
    if int(cs[0]) % every == 0:
        cs[1] = -pid_update(po, so, float(x[int(po[4])]), float(x[int(po[5])]), r_outer,
                            dt * every, -max_tilt, max_tilt)
    cs[0] += 1.0
    return pid_update(pi, si, float(x[int(pi[4])]), float(x[int(pi[5])]), cs[1] + r_inner,
                      dt, lower, upper)
