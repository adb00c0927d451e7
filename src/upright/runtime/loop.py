"""The robot's loop, sense → estimate → control → actuate, at a fixed rate, forever.

Tick k starts at the absolute deadline t_0 + k·dt (never t_prev + dt, so it cannot drift). At
each tick, exactly as in :func:`upright.simulate`: the backend is sensed (y_k); the estimator
gives x̂_k (x̂_0 is the given x0; from k = 1 it predicts with what the controller believed it
applied over the last period, and updates with y_k); the battery's reading goes to the
controller (a PWM mapper, a safety layer) if it takes one; u_k = controller(x̂_k); the backend
applies u_k until the next tick. The same estimator, controller, PWM mapper and safety objects
as the simulator run here: there is no second implementation.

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
from upright.runtime.clock import Clock, RealClock
from upright.runtime.hal import Backend
from upright.runtime.telemetry import TelemetryLog

__all__ = ["Runtime", "RuntimeRun", "Watchdog"]

STAGES = ("sense", "estimate", "control", "actuate", "log")
FLAG_IMU_MISSING, FLAG_SAFETY_OFF, FLAG_STOPPED = 1, 2, 4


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
    """

    def __init__(self, backend: Backend, estimator: Any, controller: Any, *, rate: float,
                 x0: ArrayLike = (0.0, 0.0, 0.0, 0.0), clock: Clock | None = None,
                 watchdog: Watchdog | None = None, log: str | Path | None = None,
                 block_rows: int = 50, meta: dict[str, Any] | None = None) -> None:
        self.backend, self.estimator, self.controller = backend, estimator, controller
        self.rate = positive("rate", rate, "Hz")
        self.dt = 1.0 / self.rate
        backend_rate = getattr(backend, "rate", None)
        if backend_rate is not None and abs(backend_rate - self.rate) > 1e-9 * self.rate:
            raise ParameterError("rate", rate, f"the simulated robot's rate, {backend_rate} Hz")
        design_dt = getattr(getattr(controller, "inner", controller), "dt", None)
        if isinstance(design_dt, float) and abs(design_dt - self.dt) > 1e-12 * self.dt:
            raise ParameterError("rate", rate, f"the rate the controller was designed for, "
                                 f"{1.0 / design_dt:g} Hz")
        self.x0 = np.asarray(x0, dtype=np.float64).reshape(4)
        self.clock = clock if clock is not None else RealClock()
        self.watchdog = watchdog or Watchdog()
        self.log_path = None if log is None else Path(log)
        self.block_rows = block_rows
        self.meta = dict(meta or {})

    def run(self, duration: float) -> RuntimeRun:
        """Run for ``duration`` seconds (duration·rate ticks), or until the watchdog stops it."""
        N = round(nonnegative("duration", duration, "s") * self.rate)
        backend, estimator, controller, dt = self.backend, self.estimator, self.controller, \
            self.dt
        channels = tuple(backend.channels)
        ny = len(channels)
        y_rec = np.full((N, ny), np.nan)
        xhat_rec = np.full((N, 4), np.nan)
        ucmd_rec = np.full((N, 1), np.nan)
        uapp_rec = np.full((N, 1), np.nan)
        late_rec = np.zeros(N)
        period_rec = np.zeros(N)
        flag_rec = np.zeros(N)
        stage_rec = {name: np.zeros(N) for name in STAGES}
        truth = hasattr(backend, "state")
        xtrue_rec = np.full((N, 4), np.nan) if truth else None
        columns = (["t", "lateness", "period", *[f"stage_{s}" for s in STAGES], "flags"]
                   + [f"y[{c}]" for c in channels] + [f"x_hat[{i}]" for i in range(4)]
                   + ["u_cmd[0]", "u_applied[0]", "battery"]
                   + ([f"x_true[{i}]" for i in range(4)] if truth else []))
        meta = {"rate": self.rate, "channels": list(channels), **self.meta}
        log = (TelemetryLog(self.log_path, columns, meta, block_rows=self.block_rows)
               if self.log_path is not None else None)
        events: list[dict[str, Any]] = []
        safety_seen = 0
        guard = _Guard(self, backend) if isinstance(self.clock, RealClock) else None

        def stop(k: int, why: str) -> None:
            backend.stop_motors()
            event = {"kind": "stop", "tick": k, "time": k * dt, "reason": why}
            events.append(event)
            if log is not None:
                log.event(event)

        bounds = backend.bounds()
        self._warm_up(bounds, ny)
        controller.reset()
        backend.start()
        estimator.reset(self.x0.copy())
        lower, upper = float(bounds.lower[0]), float(bounds.upper[0])
        expected = getattr(controller, "expected_input", None)
        measure = getattr(controller, "measure", None)
        imu = [i for i, c in enumerate(channels) if c in ("accel_fwd", "accel_up", "gyro")]
        believed = 0.0
        last_imu = 0
        reason = f"ran the full {duration:g} s"
        stopped = False
        k_done = 0
        clock = self.clock
        t0 = clock.now()
        previous = t0
        if guard is not None:
            guard.start(t0)
        collecting = gc.isenabled()
        gc.disable()  # no collector pause inside a period; collected after the run
        try:
            for k in range(N):
                deadline = t0 + k * dt
                clock.sleep_until(deadline)
                start = clock.now()
                late_rec[k] = start - deadline
                period_rec[k] = start - previous
                previous = start
                if guard is not None and guard.tripped is not None:
                    reason, stopped = guard.tripped, True
                    events.append({"kind": "stop", "tick": k, "time": k * dt, "reason": reason})
                    if log is not None:
                        log.event(events[-1])
                    break
                if late_rec[k] > self.watchdog.max_late * dt:
                    reason = (f"cycle overrun: tick {k} started {late_rec[k] * 1e3:.2f} ms "
                              f"after its deadline (limit {self.watchdog.max_late:g} periods "
                              f"= {self.watchdog.max_late * dt * 1e3:.2f} ms); motors stopped")
                    stop(k, reason)
                    stopped = True
                    break
                s0 = time.perf_counter()
                y = np.asarray(backend.sense(k), dtype=np.float64)
                s1 = time.perf_counter()
                y_rec[k] = y
                if all(math.isfinite(y[i]) for i in imu):
                    last_imu = k
                else:
                    flag_rec[k] += FLAG_IMU_MISSING
                    if (k - last_imu) * dt >= self.watchdog.sensor_timeout - 1e-12:
                        silent = (k - last_imu) * dt * 1e3
                        reason = (f"sensor timeout: no IMU reading for {silent:.0f} ms (limit "
                                  f"{self.watchdog.sensor_timeout * 1e3:.0f} ms) at "
                                  f"t = {k * dt:.3f} s; motors stopped")
                        stop(k, reason)
                        stopped = True
                        break
                if xtrue_rec is not None:
                    xtrue_rec[k] = backend.state  # type: ignore[attr-defined]
                x_hat = (self.x0.copy() if k == 0 else
                         np.asarray(estimator.step(y, believed, dt), dtype=np.float64))
                s2 = time.perf_counter()
                xhat_rec[k] = x_hat
                voltage = backend.battery_voltage()
                if measure is not None and voltage is not None:
                    measure(voltage)
                u_cmd = np.asarray(controller.step(x_hat[np.newaxis], dt, bounds),
                                   dtype=np.float64).reshape(1, 1)
                s3 = time.perf_counter()
                ucmd_rec[k] = u_cmd[0]
                if not (math.isfinite(x_hat.sum()) and math.isfinite(u_cmd[0, 0])):
                    what = "estimate" if not math.isfinite(x_hat.sum()) else "command"
                    reason = (f"a non-finite {what} at t = {k * dt:.3f} s was not applied; "
                              "motors stopped")
                    stop(k, reason)
                    stopped = True
                    k_done = k + 1
                    break
                applied = backend.actuate(k, u_cmd)
                s4 = time.perf_counter()
                uapp_rec[k] = applied[0]
                believed = (expected(float(u_cmd[0, 0])) if expected is not None
                            else min(max(float(u_cmd[0, 0]), lower), upper))
                if guard is not None:
                    guard.kick(clock.now())
                trips = getattr(controller, "events", None)
                if trips is not None and len(trips) > safety_seen:
                    for e in trips[safety_seen:]:
                        event = {"kind": e.kind, "tick": k, "time": e.time, "reason": e.reason}
                        events.append(event)
                        if log is not None:
                            log.event(event)
                    safety_seen = len(trips)
                if getattr(controller, "tripped", False):
                    flag_rec[k] += FLAG_SAFETY_OFF
                stage_rec["sense"][k] = s1 - s0
                stage_rec["estimate"][k] = s2 - s1
                stage_rec["control"][k] = s3 - s2
                stage_rec["actuate"][k] = s4 - s3
                if log is not None:
                    log.row(np.concatenate([
                        [k * dt, late_rec[k], period_rec[k]],
                        [stage_rec[name][k] for name in STAGES], [flag_rec[k]], y, x_hat,
                        u_cmd[0], applied[0], [math.nan if voltage is None else voltage],
                        xtrue_rec[k] if xtrue_rec is not None else []]))
                    stage_rec["log"][k] = time.perf_counter() - s4
                k_done = k + 1
                health = backend.health()
                if health is not None:
                    reason = health
                    stop(k, reason)
                    stopped = True
                    break
        finally:
            if collecting:
                gc.enable()
            if guard is not None:
                guard.stop()
            backend.stop_motors()
            if log is not None:
                log.event({"kind": "end", "ticks": k_done, "reason": reason})
                log.close()
        n = k_done
        return RuntimeRun(rate=self.rate, t=np.arange(n, dtype=np.float64) * dt, y=y_rec[:n],
                          x_hat=xhat_rec[:n],
                          u_cmd=ucmd_rec[:n], u_applied=uapp_rec[:n], lateness=late_rec[:n],
                          period=period_rec[:n],
                          stage_times={name: v[:n] for name, v in stage_rec.items()},
                          flags=flag_rec[:n],
                          x_true=None if xtrue_rec is None else xtrue_rec[:n], events=events,
                          reason=reason, stopped=stopped)


    def _warm_up(self, bounds: Any, ny: int) -> None:
        """One step of the estimator and the controller before the clock starts (compiled
        code compiles on its first call); both are reset afterwards."""
        self.estimator.reset(self.x0.copy())
        nominal = np.zeros(ny)
        nominal[1] = 9.81  # at rest upright: a_up = g
        self.estimator.step(nominal, 0.0, self.dt)
        self.controller.step(self.x0[np.newaxis], self.dt, bounds)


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
