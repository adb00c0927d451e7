"""THE tick: sense → estimate → control → hold → actuate, written once.

:func:`run_tick` is one control period of the loop, for the simulator (:func:`upright.simulate`,
:func:`upright.simulate_batch`) and the runtime (:mod:`upright.runtime`) alike; the plant side
is a :class:`~upright.interfaces.Backend` — the simulated robot
(:class:`~upright.sim.plant.SimulatedPlant`: sensors sampled from the true state, the actuator
and the RK4 physics) or the hardware.

Timing (DESIGN.md): at t_k the backend is sensed (y_k); the estimator gives x̂_k (x̂_0 = x0; from
k = 1 it predicts with what the controller believed it applied over the last period and updates
with y_k; without an estimator x̂_k = y_k, the true state); a controller that reads the battery
is given its voltage; u_k = controller(x̂_k, dt, bounds, r_k), the reference state r_k passed
only when the run has one; u_{k−d} is held (zero before the first
command exists) and the backend applies it over [t_k, t_k+1). The estimator is then told what
the controller believes the held command gives (a PWM mapper's expected torque), or the command
limited to the actuator's bounds. A non-finite estimate is never passed to the controller and a
non-finite command never applied.
"""

from __future__ import annotations

import inspect
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.control.controllers import StateFeedback
from upright.errors import ParameterError
from upright.interfaces import (
    SEED_STATE_NAMES,
    Backend,
    BelievesInput,
    Bounds,
    Controller,
    ReadsBattery,
    ReadsChannels,
    innermost,
)

__all__ = ["STAGES", "Decision", "Tick", "check_channels", "check_gain", "check_takes_reference",
           "reference_at", "reference_ticks", "run_tick"]

STAGES = ("sense", "estimate", "control", "actuate")
"""The stages of a tick whose durations :func:`run_tick` measures when asked."""


@dataclass
class Decision:
    """What one tick decided: y_k, x̂_k, u_k, the held u_{k−d} and what was applied; for a batch,
    which robots gave a non-finite command (they get zero and are stopped); ``stop`` says why
    the run cannot go on (a non-finite estimate, or command of a single robot) and
    ``stopped_in`` at which stage ("sense", "estimate" or "control")."""

    y: FloatArray
    x_hat: FloatArray
    u_cmd: FloatArray
    u_due: FloatArray
    applied: FloatArray
    voltage: float | None = None
    bad: Any = None
    stop: str | None = None
    stopped_in: str | None = None


class Tick:
    """The loop's blocks for one run and what carries between their ticks. Made at a run's
    start: it resets the controller and starts the estimator at x0 (:meth:`reset`).

    Parameters
    ----------
    controller : Controller
        Gets x̂ with shape (B, n) and returns u with shape (B, m).
    estimator : Estimator or None
        None: x̂_k = y_k (the true state).
    bounds : Bounds
        The actuator's.
    dt : float
        The control period (s).
    x0 : array, shape (B, n)
        The estimate at t_0.
    delay_ticks : int
        Hold u_{k−d}.
    n, m : int
        The plant's numbers of states and inputs (4 and 1; 6 and 2 for the turning robot).
    """

    def __init__(self, controller: Controller, estimator: Any, bounds: Bounds, dt: float,
                 x0: FloatArray, delay_ticks: int = 0, *, n: int = 4, m: int = 1) -> None:
        self.controller, self.estimator, self.bounds, self.dt = controller, estimator, bounds, dt
        self.n, self.m = n, m
        self.x0 = np.asarray(x0, dtype=np.float64).reshape(-1, n)
        self.delay = delay_ticks
        self.B = self.x0.shape[0]
        self.lower, self.upper = float(bounds.lower[0]), float(bounds.upper[0])
        self._believes = (controller.expected_input if isinstance(controller, BelievesInput)
                          else None)
        self._reads = controller.measure if isinstance(controller, ReadsBattery) else None
        self.reset()

    def reset(self) -> None:
        """A run's start: the controller reset, the estimator started at x0, nothing held."""
        self.controller.reset()
        if self.estimator is not None:
            self.estimator.reset(self.x0[0].copy())
        self.queue: deque[FloatArray] = deque(np.zeros((self.B, self.m))
                                              for _ in range(self.delay))
        self.believed: Any = 0.0 if self.m == 1 else np.zeros(self.m)

    def estimate(self, k: int, y: FloatArray) -> tuple[FloatArray, str | None]:
        """x̂_k (shape (B, n)), and why it cannot be used (non-finite), if so."""
        if self.estimator is None:
            x_hat = np.array(y, dtype=np.float64).reshape(self.B, self.n)
        elif k == 0:
            x_hat = self.x0.copy()
        else:
            one: FloatArray = np.asarray(self.estimator.step(y, self.believed, self.dt),
                                         dtype=np.float64)
            if one.shape != (self.n,):
                raise ParameterError("estimator.step()", one.shape,
                                     f"an estimate of shape ({self.n},): one value a state")
            x_hat = one[np.newaxis]
        if not math.isfinite(x_hat.sum()):  # one reduction: nan or inf anywhere
            if self.estimator is None:  # the plant's own state: the physics says why
                return x_hat, None
            return x_hat, (f"the estimator produced a non-finite estimate at t = "
                           f"{k * self.dt:.6g} s; it was not passed to the controller, and the "
                           "run stopped there")
        return x_hat, None

    def control(self, x_hat: FloatArray, voltage: float | None,
                r: FloatArray | None = None) -> tuple[FloatArray, Any]:
        """u_k (shape (B, m)) given the reference r_k (None: the controller's own), and the
        robots whose command was not finite (None: none were; theirs is set to zero)."""
        if self._reads is not None and voltage is not None:
            self._reads(voltage)
        step = self.controller.step
        command = step(x_hat, self.dt, self.bounds) if r is None else step(x_hat, self.dt,
                                                                            self.bounds, r)
        u = np.asarray(command, dtype=np.float64)
        if u.shape != (self.B, self.m):
            if u.size == self.B * self.m:  # (B,), (m,) or a scalar for one robot
                u = u.reshape(self.B, self.m)
            else:
                raise ParameterError("controller.step()", f"an array of shape {u.shape}",
                                     f"a command of shape ({self.B}, {self.m})")
        if math.isfinite(u.sum()):
            return u, None
        bad = np.asarray(~np.isfinite(u).all(axis=1))
        return np.where(bad[:, None], 0.0, u), bad

    def hold(self, u: FloatArray) -> FloatArray:
        """u_{k−d}: the command held over this period."""
        if not self.delay:
            return u
        self.queue.append(u)
        return self.queue.popleft()

    def told(self, u_due: FloatArray) -> None:
        """What the estimator will be told acted over this period (with several inputs, the
        row of them: the turning robot's two torques)."""
        if self.m > 1:
            row = u_due[0]
            self.believed = (self._believes(row) if self._believes is not None
                             else np.clip(row, self.bounds.lower, self.bounds.upper))
            return
        u = float(u_due[0, 0])
        self.believed = (self._believes(u) if self._believes is not None
                         else min(max(u, self.lower), self.upper))


Reference = Any
"""A run's reference r_k, one number for each of the plant's ``reference_names`` (the state
[x, x_dot, theta, theta_dot] to regulate to; the turning robot's [speed, yaw_rate] commands):
those numbers (constant), an (N, n) array (one row per tick) or a function of t (s) returning
them, evaluated at each t_k."""



def check_gain(controller: Controller, names: tuple[str, ...] = SEED_STATE_NAMES,
               inputs: int = 1) -> None:
    """A state feedback (under any wrappers) whose gain does not fit the robot — its inputs
    and its states ``names`` — is refused before the run, naming ``K``."""
    law = innermost(controller)
    n = len(names)
    if isinstance(law, StateFeedback) and law.K.shape != (inputs, n):
        what = "one input (the force or torque)" if inputs == 1 else f"{inputs} inputs"
        raise ParameterError("K", f"a gain of shape {law.K.shape}",
                             f"shape ({inputs}, {n}): {what} and the robot's {n} states "
                             f"[{', '.join(names)}]")


def check_channels(estimator: Any, channels: tuple[str, ...]) -> None:
    """An estimator that reads other channels than the sensors give — an EKF, a Kalman
    filter's model or a tilt filter made for another sensor suite — is refused before the
    run, naming ``estimator``: it would read the wrong number as the gyro, or past the end."""
    if not isinstance(estimator, ReadsChannels) or not isinstance(estimator.channels, tuple):
        return  # a user's estimator, or the pass-through: it says nothing of its channels
    wanted = estimator.channels
    from upright.estimate.kalman import KalmanFilter, SteadyStateKalman

    C = estimator.model.C if isinstance(estimator, KalmanFilter | SteadyStateKalman) else None
    count = len(wanted) if wanted or C is None else C.shape[0]
    if (wanted and wanted != tuple(channels)) or count != len(channels):
        raise ParameterError("estimator", type(estimator).__name__,
                             f"an estimator for the sensors' channels {tuple(channels)}, "
                             f"not {wanted or f'{count} channels'}")


def check_takes_reference(controller: Controller) -> None:
    """A clear error, before the run, when a run with a reference has a controller whose
    ``step`` cannot take one (a user's block written as ``step(x_hat, dt, bounds)``)."""
    try:
        inspect.signature(controller.step).bind(None, None, None, None)
    except TypeError:
        raise ParameterError("controller", type(controller).__name__,
                             "a controller whose step takes the reference r, step(x_hat, dt, "
                             "bounds, r), since the run has a reference") from None
    except ValueError:  # no signature to read (a builtin): let the call tell
        return


def reference_at(reference: Callable[[float], Any], k: int, dt: float,
                 names: tuple[str, ...] = SEED_STATE_NAMES) -> FloatArray:
    """r_k of a reference given as a function of t, called at t_k and checked: one finite
    number for each of ``names`` (the plant's ``reference_names``; an array reference is
    checked whole by :func:`reference_ticks`)."""
    field = f"reference({k * dt:.6g})"
    given = reference(k * dt)
    try:
        value = np.asarray(given, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(field, given, _numbers(names)) from None
    if value.shape != (len(names),) or not np.all(np.isfinite(value)):
        raise ParameterError(field, given, _numbers(names, "finite "))
    return value


def _numbers(names: tuple[str, ...], kind: str = "") -> str:
    return f"{len(names)} {kind}numbers [{', '.join(names)}]"


def reference_ticks(reference: Reference, N: int, dt: float,
                    names: tuple[str, ...] = SEED_STATE_NAMES) -> FloatArray:
    """r_k for k = 0 … N−1, shape (N, len(names)), checked (a clear error naming
    ``reference``)."""
    n = len(names)
    if callable(reference):
        return np.array([reference_at(reference, k, dt, names) for k in range(N)]).reshape(N, n)
    want = (f"{_numbers(names)}, an array with a row of {n} per tick or a function of t (s) "
            f"returning {n} numbers")
    try:
        array = np.array(reference, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError("reference", reference, want) from None
    if array.shape == (n,):
        array = np.tile(array, (N, 1))
    elif array.ndim != 2 or array.shape[1] != n or array.shape[0] < N:
        shown = reference if array.ndim < 2 else f"an array of shape {array.shape}"
        raise ParameterError("reference", shown, f"{want}; the run has {N} ticks")
    if not np.all(np.isfinite(array)):
        raise ParameterError("reference", reference, "finite numbers")
    return array[:N]


def run_tick(k: int, tick: Tick, backend: Backend, *,
             check_sensors: Callable[[int, FloatArray], str | None] | None = None,
             stages: dict[str, FloatArray] | None = None,
             r: FloatArray | None = None, at: int | None = None) -> Decision:
    """One control period: sense, estimate, control, hold, actuate (this module's docstring),
    with the reference ``r`` (r_k) given to the controller, if any.

    ``check_sensors`` may stop the tick after sensing (the runtime's sensor timeout: the motors
    are not driven then); ``stages`` receives each stage's duration (s) at index ``at``
    (default k)."""
    s0 = time.perf_counter() if stages is not None else 0.0
    y = np.asarray(backend.sense(k), dtype=np.float64)
    s1 = time.perf_counter() if stages is not None else 0.0
    empty = np.zeros((tick.B, tick.m))
    if check_sensors is not None:
        why = check_sensors(k, y)
        if why is not None:
            return Decision(y, np.full((tick.B, tick.n), np.nan), empty, empty, empty, stop=why,
                            stopped_in="sense")
    x_hat, why = tick.estimate(k, y)
    s2 = time.perf_counter() if stages is not None else 0.0
    if why is not None:
        return Decision(y, x_hat, empty, empty, empty, stop=why, stopped_in="estimate")
    voltage = backend.battery_voltage()
    u, bad = tick.control(x_hat, voltage, r)
    s3 = time.perf_counter() if stages is not None else 0.0
    if bad is not None and tick.B == 1:
        return Decision(y, x_hat, np.full((1, tick.m), np.nan), empty, empty, voltage, bad=bad,
                        stop=f"the controller commanded a non-finite force at t = "
                             f"{k * tick.dt:.6g} s; it was not applied, and the run stopped "
                             "there", stopped_in="control")
    due = tick.hold(u)
    applied = np.asarray(backend.actuate(k, due), dtype=np.float64)
    tick.told(due)
    if stages is not None:
        s4 = time.perf_counter()
        for name, value in zip(STAGES, (s1 - s0, s2 - s1, s3 - s2, s4 - s3), strict=True):
            stages[name][k if at is None else at] = value
    return Decision(y, x_hat, u, due, applied, voltage, bad=bad)
