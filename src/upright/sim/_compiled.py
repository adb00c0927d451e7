"""The compiled engine: the tick of :mod:`upright.sim.tick` as compiled loops, for the blocks
it covers (:func:`compiled_why_not` says which it does not).

- :func:`upright.sim._feedback.run_feedback` (its own module): B robots on the true state
  under a controller (state feedback, PID, cascade) through a static limit, in the kernel for
  their plant's and drive law's kinds, with this module's control tick;
- :func:`upright.sim._stack.stack_run` (its own module): one robot, IMU + encoder → EKF →
  controller → limit → RK4.

The same steps in the same order with the same pieces as the reference tick: the sampler of
:mod:`upright.sense._kernels`, the EKF step of :mod:`upright.estimate._ekf`, the physics of
:mod:`upright.plants.integrate`, the PID's and the cascade's own float arithmetic
(:func:`~upright.control.controllers.pid_update`, compiled here). Its noise is the run
generator's, drawn in the same order (biases and scales, then six normals a tick). Tests hold it
to the reference tick bit for bit.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._codes import (
    CASCADE_LAW,
    PID_LAW,
)
from upright._specialise import specialised
from upright.actuate import pwm, safety
from upright.actuate.motors import MotorDrive
from upright.actuate.saturation import Ideal, Saturation
from upright.control import controllers
from upright.control.controllers import PID, CascadePID, StateFeedback
from upright.estimate import filters
from upright.estimate.kalman import ExtendedKalmanFilter, KalmanFilter, SteadyStateKalman
from upright.interfaces import Kernel

__all__ = [
    "compiled_why_not",
    "control_step",
    "controller_arrays",
    "made",
]


def _jit_with(function: Any, **calls: Any) -> Any:
    """``function`` compiled (cached on disk) with the plain functions it calls by these names
    replaced by their compiled versions: the same source serves Python and the engine."""
    return numba.njit(cache=True)(specialised(function, function.__qualname__, **calls))


_pid = numba.njit(cache=True)(controllers.pid_update)
_tilt = numba.njit(cache=True)(filters.tilt_update)
EST_EKF, EST_KF, EST_STEADY, EST_TILT = 0, 1, 2, 3
_cascade = _jit_with(controllers.cascade_update, pid_update=_pid)
NP, NS = controllers.PID_PARAMS, controllers.PID_STATE


# The controller kind (CK) and the wrappers (SAFE, MAPPED: 1 with, 0 without) of the copies
# _tick_kernels makes for one controller: constants there, so numba compiles only the branches
# that controller runs; -1 here, where the arguments choose at run time (the batch kernels).
CK, SAFE, MAPPED = -1, -1, -1


@numba.njit(cache=True)
def control_step(ck: int, cp: Any, cs: Any, x: Any, r: Any, dt: float, lo: float,
                 hi: float) -> float:
    """u_k of controller kind ``ck`` (parameters cp, this robot's run state cs) at x̂ = x and
    reference r (empty: the controller's own): u = offset − Σ x_n K_n (in StateFeedback's
    order; offset = u_eq + Σ r_n K_n with a reference), or the PID's or the cascade's own
    :func:`~upright.control.controllers.pid_update` arithmetic."""
    has_r = r.shape[0] > 0
    if CK == PID_LAW or (CK < 0 and ck == PID_LAW):
        setpoint = r[int(cp[4])] if has_r else cp[3]
        u: float = _pid(cp, cs, x[int(cp[4])], x[int(cp[5])], setpoint, dt, lo, hi)
        return u
    if CK == CASCADE_LAW or (CK < 0 and ck == CASCADE_LAW):
        r_outer = r[int(cp[NP + 4])] if has_r else cp[NP + 3]
        r_inner = r[int(cp[4])] if has_r else cp[3]
        v: float = _cascade(cp[:NP], cs[:NS], cp[NP:2 * NP], cs[NS:2 * NS], cs[2 * NS:], x,
                            r_outer, r_inner, dt, lo, hi, cp[2 * NP], int(cp[2 * NP + 1]))
        return v
    offset = cp[0]
    if has_r:  # StateFeedback.offset_at's order
        acc_r = r[0] * cp[1]
        for n in range(1, 4):
            acc_r += r[n] * cp[1 + n]
        offset = cp[5] + acc_r
    acc = 0.0
    for n in range(4):
        acc += x[n] * cp[1 + n]
    w: float = offset - acc
    return w


NSP, NSS = 5, safety.SAFETY_STATE  # the safety layer's parameters and state
NMP = 11  # the PWM mapper's parameters (pwm_duty's mp); its state: [speed, saturated]
SAFETY_ON, MAPPER_ON = 1, 2  # wrapper flags
_duty = numba.njit(cache=True)(pwm.pwm_duty)
_range = numba.njit(cache=True)(pwm.command_range)
_believed = numba.njit(cache=True)(pwm.believed_command)
_trip = numba.njit(cache=True)(safety.safety_trip)
_gate = _jit_with(safety.safety_gate, safety_trip=_trip)


@numba.njit(cache=True)
def _mapped(wk: int, wp: Any, ws: Any, ck: int, cp: Any, cs: Any, x: Any, r: Any,
            dt: float, lo: float, hi: float) -> float:
    """The law's command, through the PWM mapper when there is one (the range of commands it
    does not clip at the wheels' speed given to the law as its bounds, the command turned into
    a duty)."""
    if MAPPED == 1 or (MAPPED < 0 and wk & MAPPER_ON):
        mp = wp[NSP:]
        speed = x[1] / mp[9] + x[3]
        low, high = _range(mp, speed)
        torque = control_step(ck, cp, cs, x, r, dt, low, high)
        ws[NSS] = speed
        if not math.isfinite(torque):
            return math.nan
        ws[NSS + 1] = 0.0 if (low <= torque and torque <= high) else 1.0
        d: float = _duty(mp, torque, speed)
        return d
    return control_step(ck, cp, cs, x, r, dt, lo, hi)


@numba.njit(cache=True)
def control_tick(wk: int, wp: Any, ws: Any, cs0: Any, ev: Any, nev: Any, ck: int, cp: Any,
                 cs: Any, x: Any, r: Any, dt: float, lo: float, hi: float) -> float:
    """u_k of the controller as it runs on the robot: the safety layer's gate
    (:func:`~upright.actuate.safety.safety_gate`; its trips and re-arms recorded in ev as
    [code, time, tilt, time over, battery]), the mapper, the law; the law's state back to cs0
    while the motors are held off."""
    if SAFE == 0 or (SAFE < 0 and not wk & SAFETY_ON):
        return _mapped(wk, wp, ws, ck, cp, cs, x, r, dt, lo, hi)
    ss = ws[:NSS]
    gate = _gate(wp[:NSP], ss, abs(x[2]), dt)
    if gate == safety.RUN:
        u = _mapped(wk, wp, ws, ck, cp, cs, x, r, dt, lo, hi)
        if math.isfinite(u):
            return u
        gate = _trip(ss, safety.TRIP_NONFINITE)
    for n in range(cs.shape[0]):  # the inner controllers reset: no windup while off
        cs[n] = cs0[n]
    ws[NSS] = 0.0
    ws[NSS + 1] = 0.0
    if gate != safety.HOLD:
        e = nev[0]
        ev[e, 0], ev[e, 1], ev[e, 2], ev[e, 3], ev[e, 4] = gate, ss[5], ss[6], ss[7], ss[4]
        nev[0] = e + 1
    return 0.0


@numba.njit(cache=True)
def believed_input(wk: int, wp: Any, ws: Any, u: float, lo: float, hi: float) -> float:
    """What the estimator is told the held command u gives (the reference tick's ``told``)."""
    if (SAFE == 1 or (SAFE < 0 and wk & SAFETY_ON)) and ws[3] != 0.0:
        return 0.0
    if MAPPED == 1 or (MAPPED < 0 and wk & MAPPER_ON):
        t: float = _believed(wp[NSP:], u, ws[NSS])
        return t
    if SAFE == 1 or (SAFE < 0 and wk & SAFETY_ON):
        return u
    return min(max(u, lo), hi)


@functools.cache
def _tick_kernels(wk: int, ck: int) -> tuple[Any, Any]:
    """(control_tick, believed_input) compiled for the wrapper flags wk and the controller kind
    ck alone (-1, -1: any, chosen at run time)."""
    if wk < 0:
        return control_tick, believed_input
    safe, mapped = int(bool(wk & SAFETY_ON)), int(bool(wk & MAPPER_ON))
    name = f"w{wk}_c{ck}"

    def copy(function: Any, suffix: str, **globals_: Any) -> Any:
        return made(numba.njit(cache=True)(specialised(
            function.py_func, f"{function.py_func.__name__}_{suffix}", **globals_)))

    step = copy(control_step, f"c{ck}", CK=ck)
    mapped_ = copy(_mapped, name, MAPPED=mapped, control_step=step)
    tick = copy(control_tick, name, SAFE=safe, _mapped=mapped_)
    return tick, copy(believed_input, f"w{wk}", SAFE=safe, MAPPED=mapped)


def wrapper_arrays(controller: Any, voltage: float | None, N: int) -> tuple[Any, ...]:
    """(wk, wp, ws, ev, nev, law) of a controller under a safety layer and/or a PWM mapper:
    their parameters and start states, at the battery reading the run's ticks give them."""
    wk, wp, ws = 0, np.zeros(NSP + NMP), np.zeros(NSS + 2)
    law = controller
    if isinstance(law, safety.Safety):
        wk |= SAFETY_ON
        wp[:NSP] = law.params()
        ws[:NSS] = safety.initial_safety_state()
        if voltage is not None:
            ws[4] = voltage
        law = law.inner
    if isinstance(law, pwm.PwmMapper):
        wk |= MAPPER_ON
        wp[NSP:] = law.params()
        if voltage is not None:
            wp[NSP + 7] = voltage
        law = law.inner
    return wk, wp, ws, np.zeros((N, 5)), np.zeros(1, dtype=np.int64), law


def keep_wrapper_state(controller: Any, voltage: float | None, ws: Any, ev: Any,
                       nev: Any) -> None:
    """A compiled run's end as the wrappers' own state: the safety layer's trips and re-arms
    as its events, the PWM mapper's last battery reading, speed and saturation."""
    law = controller
    if isinstance(law, safety.Safety):
        law.events = []
        for code, t, tilt, over, volts in ev[:int(nev[0])]:
            record = [0.0, 0.0, 0.0, 0.0, volts, t, tilt, over]
            law.events.append(safety.safety_event(law, int(code), record))
        law.restore(ws[:NSS])
        law = law.inner
    if isinstance(law, pwm.PwmMapper):
        if voltage is not None:
            law.measure(voltage)
        law.restore(ws[NSS], bool(ws[NSS + 1]))


def controller_arrays(controller: Kernel, B: int) -> tuple[int, Any, Any]:
    """(kind, cp, cs (B, …)) of a law the compiled engine covers, in its reset state: what
    its kernel interface hands over (:class:`~upright.interfaces.Kernel`)."""
    return (int(controller.kind), np.asarray(controller.params(), dtype=np.float64),
            np.tile(np.asarray(controller.initial_state(), dtype=np.float64), (B, 1)))


MADE: dict[str, Any] = {}  # the kernels the factories below compiled, by name


def made(kernel: Any) -> Any:
    """``kernel``, kept in :data:`MADE` by its name."""
    MADE[kernel.py_func.__name__] = kernel
    return kernel


def compiled_why_not(controller: Any, actuator: Any, sensors: Any, estimator: Any,
                     robots: int = 1, dt: float | None = None) -> str | None:
    """None when the compiled engine covers the run, else what it does not cover."""
    law = controller
    if type(law) is safety.Safety:
        law = law.inner
    if type(law) is pwm.PwmMapper:
        law = law.inner
    if law is not controller and robots != 1:
        return "the safety layer and the PWM mapper run one robot"
    if type(law) not in (StateFeedback, PID, CascadePID):
        return (f"the controller is a {type(law).__name__}, not StateFeedback, PID or "
                "CascadePID (under a safety layer and a PWM mapper, if any)")
    if isinstance(law, StateFeedback) and law.dt is not None:
        return "the state feedback was designed for a sampling period (dlqr)"
    if isinstance(law, StateFeedback) and law.K.shape != (1, 4):
        return f"the gain has shape {law.K.shape}, not (1, 4)"
    if type(actuator) not in (Ideal, Saturation, MotorDrive):
        return (f"the actuator is a {type(actuator).__name__}, not Ideal, Saturation or "
                "MotorDrive")
    if sensors is None:
        return None
    shipped = (ExtendedKalmanFilter, KalmanFilter, SteadyStateKalman, filters.RawTilt,
               filters.ComplementaryFilter, filters.TiltKalman)
    if type(estimator) not in shipped:
        return (f"the estimator is a {type(estimator).__name__}, not the EKF, a Kalman filter "
                "or a tilt filter")
    if sensors.imu is None or sensors.full_state is not None:
        return "the sensors are not an IMU (+ encoder)"
    if sensors.dropouts or sensors.stuck or sensors.outliers:
        return "the sensors inject faults"
    # the estimator's channels are the sensors' (checked before: sim.tick.check_channels)
    if isinstance(estimator, KalmanFilter | SteadyStateKalman):
        m = estimator.model
        if dt is not None and abs(dt - m.dt) > 1e-12 * m.dt:
            return "the Kalman filter's model was discretised at another period"
    return None
