"""The robot's loop, sense → estimate → control → actuate, at a fixed rate, forever.

Tick k starts at the absolute deadline t_0 + k·dt (never t_prev + dt, so it cannot drift). Each
tick is :func:`upright.sim.tick.run_tick`, the simulator's own: the backend is sensed (y_k); the
estimator gives x̂_k (x̂_0 is the given x0; from k = 1 it predicts with what the controller
believed it applied over the last period, and updates with y_k); the battery's reading goes to
the controller (a PWM mapper, a safety layer) if it takes one; u_k = controller(x̂_k); the
backend applies u_k until the next tick. The runtime adds the clock, the watchdog, the timing
and the log around it.

The watchdog stops the motors (and the loop) when a tick starts more than ``max_late`` periods
after its deadline, when no IMU reading has come for ``sensor_timeout`` seconds, or when a
command is not finite; on the real clock a watchdog thread also stops them if the loop itself
hangs, within one period of the limit. Every stop, and every trip of a safety layer, is logged
with its time and reason.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, nonnegative, positive
from upright.errors import ParameterError
from upright.interfaces import Guarded, design_dt
from upright.runtime.clock import Clock, RealClock
from upright.runtime.hal import Backend
from upright.runtime.telemetry import TelemetryLog
from upright.sim.plant import SimulatedPlant
from upright.sim.tick import STAGES as TICK_STAGES
from upright.sim.tick import (
    Reference,
    Tick,
    check_takes_reference,
    reference_at,
    reference_ticks,
    run_tick,
)

__all__ = ["Runtime", "RuntimeRun", "Watchdog"]

STAGES = (*TICK_STAGES, "log")
FLAG_IMU_MISSING, FLAG_SAFETY_OFF = 1, 2  # telemetry "flags": bits


@dataclass(frozen=True)
class Watchdog:
    """When the motors must stop.

    max_late : a tick that starts more than this many periods after its deadline (an overrun);
    sensor_timeout : seconds without an IMU reading;
    """

    max_late: float = 2.0
    sensor_timeout: float = 0.02

    def __post_init__(self) -> None:
        positive("max_late", self.max_late, "periods")
        positive("sensor_timeout", self.sensor_timeout, "s")


@dataclass
class RuntimeRun:
    """What a run of the loop did: per tick (arrays over the ticks run) and in summary."""

    rate: float
    t: FloatArray
    y: FloatArray
    x_hat: FloatArray
    u_cmd: FloatArray
    u_applied: FloatArray
    lateness: FloatArray
    period: FloatArray
    stage_times: dict[str, FloatArray]
    flags: FloatArray
    x_true: FloatArray | None
    events: list[dict[str, Any]] = field(default_factory=list)
    reason: str = ""
    stopped: bool = False

    @property
    def ticks(self) -> int:
        """Ticks run."""
        return int(self.t.size)

    def timing(self) -> dict[str, Any]:
        """Period, lateness percentiles, overruns and each stage's compute time (s)."""
        late = self.lateness
        dt = 1.0 / self.rate

        def pct(values: FloatArray, q: float) -> float:
            return float(np.percentile(values, q)) if values.size else math.nan

        periods = self.period[1:]
        return {
            "rate": self.rate, "ticks": self.ticks,
            "period_mean": float(periods.mean()) if periods.size else math.nan,
            "period_std": float(periods.std()) if periods.size else math.nan,
            "lateness_p50": pct(late, 50), "lateness_p90": pct(late, 90),
            "lateness_p99": pct(late, 99), "lateness_max": float(late.max()) if late.size
            else math.nan,
            "overruns": int(np.sum(late > dt)),
            "stages": {name: {"mean": float(v.mean()) if v.size else math.nan,
                              "p99": pct(v, 99), "max": float(v.max()) if v.size else math.nan}
                       for name, v in self.stage_times.items()},
        }


class Runtime:
    """The loop: a backend, an estimator, a controller, at ``rate`` Hz on ``clock``.

    Parameters
    ----------
    backend : Backend
        The robot (hardware, or :class:`~upright.runtime.simulated.SimulatedBackend`).
    estimator : Estimator
        Turns y_k into x̂_k (``reset(x0)``, ``step(y, u, dt)``).
    controller : Controller
        u_k = controller.step(x̂_k, dt, bounds); a PWM mapper and a safety layer are
        controllers too.
    rate : float
        Hz.
    x0 : array_like
        The estimate to start from (x̂_0).
    clock : Clock
        :class:`RealClock` (default) or :class:`VirtualClock`.
    watchdog : Watchdog
        When the motors must stop.
    log : str or Path, optional
        The telemetry log to write; ``block_rows`` rows per block.
    reference : array_like or callable, optional
        The reference state r_k given to the controller each tick, as in
        :func:`upright.simulate`: 4 numbers, a row of 4 per tick, or a function of t (s) —
        called at each tick, so it can follow a person's commands.
    """

    def __init__(self, backend: Backend, estimator: Any, controller: Any, *, rate: float,
                 x0: ArrayLike = (0.0, 0.0, 0.0, 0.0), clock: Clock | None = None,
                 watchdog: Watchdog | None = None, log: str | Path | None = None,
                 block_rows: int = 50, meta: dict[str, Any] | None = None,
                 reference: Reference = None) -> None:
        self.backend, self.estimator, self.controller = backend, estimator, controller
        self.rate = positive("rate", rate, "Hz")
        self.dt = 1.0 / self.rate
        if isinstance(backend, SimulatedPlant) and abs(backend.dt - self.dt) > 1e-12 * self.dt:
            raise ParameterError("rate", rate, f"the simulated robot's rate, "
                                 f"{1.0 / backend.dt:g} Hz")
        designed = design_dt(controller)  # under the safety layer and the PWM mapper
        if designed is not None and abs(designed - self.dt) > 1e-12 * self.dt:
            raise ParameterError("rate", rate, f"the rate the controller was designed for, "
                                 f"{1.0 / designed:g} Hz")
        self.x0 = np.asarray(x0, dtype=np.float64).reshape(4)
        self.clock = clock if clock is not None else RealClock()
        self.watchdog = watchdog or Watchdog()
        self.log_path = None if log is None else Path(log)
        self.block_rows = block_rows
        self.meta = dict(meta or {})
        self.reference = reference
        if reference is not None:
            check_takes_reference(controller)

    def run(self, duration: float) -> RuntimeRun:
        """Run for ``duration`` seconds (duration·rate ticks), or until the watchdog stops it."""
        N = round(nonnegative("duration", duration, "s") * self.rate)
        ref = self.reference
        self._r = None if ref is None or callable(ref) else reference_ticks(ref, N, self.dt)
        backend = self.backend
        record = _Record(N, tuple(backend.channels), truth=isinstance(backend, SimulatedPlant))
        log = (TelemetryLog(self.log_path, record.columns,
                            {"rate": self.rate, "channels": list(record.channels), **self.meta},
                            block_rows=self.block_rows) if self.log_path is not None else None)
        bounds = backend.bounds()
        self._warm_up(bounds, len(record.channels))
        backend.start()
        # the tick resets the controller and the estimator: after the warm-up's steps
        tick = Tick(self.controller, self.estimator, bounds, self.dt, self.x0[np.newaxis])
        loop = _Loop(tick, record, log, self.controller)
        loop.watchdog = self.watchdog
        guard = _Guard(self, backend) if isinstance(self.clock, RealClock) else None
        reason = f"ran the full {duration:g} s"
        collecting = gc.isenabled()
        gc.disable()  # no collector pause inside a period; collected after the run
        t0 = self.clock.now()
        loop.previous = t0
        if guard is not None:
            guard.start(t0)
        try:
            for k in range(N):
                why = self._tick(k, t0 + k * self.dt, loop, guard)
                if why is not None:
                    reason = why
                    loop.stop(k, why, backend, self.dt)
                    break
        finally:
            if collecting:
                gc.enable()
            if guard is not None:
                guard.stop()
            backend.stop_motors()
            if log is not None:
                log.event({"kind": "end", "ticks": loop.done, "reason": reason})
                log.close()
        return record.result(self.rate, loop.done, loop.events, reason, loop.stopped)

    def _tick(self, k: int, deadline: float, loop: _Loop, guard: _Guard | None) -> str | None:
        """Tick k, as the simulator's: None, or why the motors must stop."""
        backend, dt, rec = self.backend, self.dt, loop.record
        self.clock.sleep_until(deadline)
        start = self.clock.now()
        rec.late[k], rec.period[k] = start - deadline, start - loop.previous
        loop.previous = start
        if guard is not None and guard.tripped is not None:
            return guard.tripped
        if rec.late[k] > self.watchdog.max_late * dt:
            return (f"cycle overrun: tick {k} started {rec.late[k] * 1e3:.2f} ms after its "
                    f"deadline (limit {self.watchdog.max_late:g} periods = "
                    f"{self.watchdog.max_late * dt * 1e3:.2f} ms); motors stopped")
        if rec.x_true is not None:
            assert isinstance(backend, SimulatedPlant)
            rec.x_true[k] = backend.state
        r = (self._r[k] if self._r is not None else None if self.reference is None
             else reference_at(self.reference, k, dt))
        decided = run_tick(k, loop.tick, backend, check_sensors=loop.check_sensors,
                           stages=rec.stages, r=r)
        rec.y[k] = decided.y
        if decided.stop is not None:
            if decided.stopped_in == "sense":  # the sensor timeout: nothing was estimated
                return decided.stop
            loop.done = k + 1
            rec.x_hat[k], rec.u_cmd[k] = decided.x_hat[0], decided.u_cmd[0]
            return f"{decided.stop}; motors stopped"
        rec.x_hat[k], rec.u_cmd[k], rec.u_applied[k] = (decided.x_hat[0], decided.u_cmd[0],
                                                        decided.applied[0])
        if guard is not None:
            guard.kick(self.clock.now())
        loop.safety(k)
        if loop.log is not None:
            s4 = time.perf_counter()
            loop.log.row(rec.row(k, dt, decided.voltage))
            rec.stages["log"][k] = time.perf_counter() - s4
        loop.done = k + 1
        return backend.health()

    def _warm_up(self, bounds: Any, ny: int) -> None:
        """One step of the estimator and the controller before the clock starts (compiled
        code compiles on its first call); both are reset afterwards."""
        if self.estimator is not None:
            self.estimator.reset(self.x0.copy())
            nominal = np.zeros(ny)
            nominal[1] = 9.81  # at rest upright: a_up = g
            self.estimator.step(nominal, 0.0, self.dt)
        self.controller.step(self.x0[np.newaxis], self.dt, bounds)


class _Record:
    """The arrays of a run, filled tick by tick, and the telemetry row of a tick."""

    def __init__(self, N: int, channels: tuple[str, ...], *, truth: bool) -> None:
        self.channels = channels
        self.imu = [i for i, c in enumerate(channels) if c in ("accel_fwd", "accel_up", "gyro")]
        self.y = np.full((N, len(channels)), np.nan)
        self.x_hat = np.full((N, 4), np.nan)
        self.u_cmd = np.full((N, 1), np.nan)
        self.u_applied = np.full((N, 1), np.nan)
        self.late, self.period, self.flags = np.zeros(N), np.zeros(N), np.zeros(N)
        self.stages = {name: np.zeros(N) for name in STAGES}
        self.x_true = np.full((N, 4), np.nan) if truth else None
        self.columns = (["t", "lateness", "period", *[f"stage_{s}" for s in STAGES], "flags"]
                        + [f"y[{c}]" for c in channels] + [f"x_hat[{i}]" for i in range(4)]
                        + ["u_cmd[0]", "u_applied[0]", "battery"]
                        + ([f"x_true[{i}]" for i in range(4)] if truth else []))

    def row(self, k: int, dt: float, voltage: float | None) -> FloatArray:
        return np.concatenate([
            [k * dt, self.late[k], self.period[k]], [self.stages[n][k] for n in STAGES],
            [self.flags[k]], self.y[k], self.x_hat[k], self.u_cmd[k], self.u_applied[k],
            [math.nan if voltage is None else voltage],
            self.x_true[k] if self.x_true is not None else []])

    def result(self, rate: float, n: int, events: list[dict[str, Any]], reason: str,
               stopped: bool) -> RuntimeRun:
        return RuntimeRun(rate=rate, t=np.arange(n, dtype=np.float64) / rate, y=self.y[:n],
                          x_hat=self.x_hat[:n], u_cmd=self.u_cmd[:n],
                          u_applied=self.u_applied[:n], lateness=self.late[:n],
                          period=self.period[:n],
                          stage_times={name: v[:n] for name, v in self.stages.items()},
                          flags=self.flags[:n],
                          x_true=None if self.x_true is None else self.x_true[:n],
                          events=events, reason=reason, stopped=stopped)


class _Loop:
    """What carries from tick to tick besides the tick's own state: the last IMU reading, the
    safety layer's events seen, the telemetry log."""

    def __init__(self, tick: Tick, record: _Record, log: TelemetryLog | None,
                 controller: Any) -> None:
        self.tick, self.record, self.log, self.controller = tick, record, log, controller
        self.watchdog: Watchdog | None = None
        self.dt = tick.dt
        self.last_imu = 0
        self.previous = 0.0
        self.done = 0
        self.stopped = False
        self.events: list[dict[str, Any]] = []
        self._safety_seen = 0

    def check_sensors(self, k: int, y: FloatArray) -> str | None:
        """Flag a tick without an IMU reading; stop after ``sensor_timeout`` of them."""
        rec = self.record
        if all(math.isfinite(y[i]) for i in rec.imu):
            self.last_imu = k
            return None
        rec.flags[k] += FLAG_IMU_MISSING
        silent = (k - self.last_imu) * self.dt
        assert self.watchdog is not None
        limit = self.watchdog.sensor_timeout
        if silent >= limit - 1e-12:
            return (f"sensor timeout: no IMU reading for {silent * 1e3:.0f} ms (limit "
                    f"{limit * 1e3:.0f} ms) at t = {k * self.dt:.3f} s; motors stopped")
        return None

    def event(self, event: dict[str, Any]) -> None:
        self.events.append(event)
        if self.log is not None:
            self.log.event(event)

    def stop(self, k: int, why: str, backend: Backend, dt: float) -> None:
        """Motors off, and the reason logged."""
        backend.stop_motors()
        self.stopped = True
        self.event({"kind": "stop", "tick": k, "time": k * dt, "reason": why})

    def safety(self, k: int) -> None:
        """Log the safety layer's new trips and re-arms; flag the ticks it holds the motors."""
        if not isinstance(self.controller, Guarded):
            return
        trips = self.controller.events
        if len(trips) > self._safety_seen:
            for e in trips[self._safety_seen:]:
                self.event({"kind": e.kind, "tick": k, "time": e.time, "reason": e.reason})
            self._safety_seen = len(trips)
        if self.controller.tripped:
            self.record.flags[k] += FLAG_SAFETY_OFF


class _Guard:
    """The watchdog thread of the real clock: motors off if the loop has not finished a tick
    for more than (1 + max_late) periods, checked every half period."""

    def __init__(self, runtime: Runtime, backend: Backend) -> None:
        self.limit = (1.0 + runtime.watchdog.max_late) * runtime.dt
        self.every = runtime.dt / 2
        self.backend = backend
        self.tripped: str | None = None
        self.stopped_at: float | None = None
        self._last = 0.0
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True, name="upright-watchdog")

    def start(self, now: float) -> None:
        self._last = now
        self._thread.start()

    def kick(self, now: float) -> None:
        self._last = now

    def stop(self) -> None:
        self._done.set()
        self._thread.join()

    def _watch(self) -> None:
        while not self._done.wait(self.every):
            self.check(time.perf_counter())

    def check(self, now: float) -> bool:
        """Stop the motors if the loop's last tick ended more than the limit ago (True then).
        Checked every half period, so the motors stop within a period of the limit."""
        if self.tripped is None and now - self._last > self.limit:
            self.backend.stop_motors()
            self.stopped_at = now
            self.tripped = (f"cycle overrun: the loop finished no tick for "
                            f"{(now - self._last) * 1e3:.1f} ms (limit {self.limit * 1e3:.1f} "
                            "ms); the watchdog stopped the motors")
        return self.tripped is not None
