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

import contextlib
import gc
import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, nonnegative, positive
from upright.control.retune import retunable
from upright.errors import ParameterError
from upright.interfaces import Guarded, ReadsTerminal, TimesOut, design_dt
from upright.runtime.clock import Clock, RealClock
from upright.runtime.hal import Backend
from upright.runtime.record import RuntimeRun, _Record, command_source
from upright.runtime.telemetry import TelemetryLog
from upright.sim.plant import SimulatedPlant
from upright.sim.tick import (
    Reference,
    Tick,
    check_channels,
    check_gain,
    check_takes_reference,
    reference_at,
    reference_ticks,
    run_tick,
)

__all__ = ["Runtime", "RuntimeRun", "Watchdog"]

FLAG_IMU_MISSING, FLAG_SAFETY_OFF, FLAG_COMMAND_TIMEOUT = 1, 2, 4  # telemetry "flags": bits


VIRTUAL_BACKLOG = 2
"""Blocks a virtual-clock run may run ahead of its log's writer: such a run is as fast as the
CPU, faster than the disk's fsync, and waits for the disk past this (a real-time loop never
waits for the disk)."""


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
    window : float
        Seconds of per-tick arrays the result keeps (the last ones); the log keeps every
        tick and the timing summary covers the whole run, so memory stays constant.
    on_log_failure : {"stop", "continue"}
        When the telemetry log cannot be written: stop the motors and the run (the default:
        a run you cannot inspect is a run you cannot trust), or balance on without it. Either
        way the result's ``status`` is ``"telemetry"`` and ``log_error`` says what failed.
    reference : array_like or callable, optional
        The reference state r_k given to the controller each tick, as in
        :func:`upright.simulate`: 4 numbers, a row of 4 per tick, or a function of t (s) —
        called at each tick, so it can follow a person's commands (the turning robot's are
        its [speed, yaw_rate] commands: :mod:`upright.runtime.commands`).
    tuning : object with ``take_gains()``, optional
        Where new gains come from while it runs (:class:`~upright.runtime.commands.UdpCommands`:
        ``{"gains": K, "ramp": s}`` datagrams), when the reference is not it.
    """

    def __init__(self, backend: Backend, estimator: Any, controller: Any, *, rate: float,
                 x0: ArrayLike | None = None, clock: Clock | None = None,
                 watchdog: Watchdog | None = None, log: str | Path | None = None,
                 block_rows: int = 50, meta: dict[str, Any] | None = None,
                 reference: Reference = None, window: float = 60.0,
                 on_log_failure: str = "stop", tuning: Any = None) -> None:
        self.backend, self.estimator, self.controller = backend, estimator, controller
        # where new gains come from: the tuning source's ``take_gains()``, else the
        # reference's when it has one (the turning robot's UDP carries both)
        self._take_gains = getattr(tuning if tuning is not None else reference, "take_gains",
                                   None)
        self.rate = positive("rate", rate, "Hz")
        self.dt = 1.0 / self.rate
        if isinstance(backend, SimulatedPlant) and abs(backend.dt - self.dt) > 1e-12 * self.dt:
            raise ParameterError("rate", rate, f"the simulated robot's rate, "
                                 f"{1.0 / backend.dt:g} Hz")
        designed = design_dt(controller)  # under the safety layer and the PWM mapper
        if designed is not None and abs(designed - self.dt) > 1e-12 * self.dt:
            raise ParameterError("rate", rate, f"the rate the controller was designed for, "
                                 f"{1.0 / designed:g} Hz")
        self.names: tuple[str, ...] = tuple(backend.names)
        self.m = int(backend.m)
        self.reference_names = tuple(backend.reference_names)
        n = len(self.names)
        self.x0 = (np.zeros(n) if x0 is None
                   else np.asarray(x0, dtype=np.float64).reshape(n))
        self.clock = clock if clock is not None else RealClock()
        self.watchdog = watchdog or Watchdog()
        self.log_path = None if log is None else Path(log)
        self.block_rows = block_rows
        self.meta = dict(meta or {})
        if controller is not None:
            check_gain(controller, self.names, self.m)
        check_channels(estimator, tuple(backend.channels))
        self.reference = reference
        self.window = positive("window", window, "s")
        if on_log_failure not in ("stop", "continue"):
            raise ParameterError("on_log_failure", on_log_failure, "'stop' or 'continue'")
        self.on_log_failure = on_log_failure
        self._signals = _Signals(backend)
        self.latest: tuple[float, Any, float | None] | None = None
        """(t, x̂, battery volts or None) of the newest tick, for a live display (one
        assignment a tick; x̂ is the tick's own array, a reader copies what it shows)."""
        if reference is not None:
            check_takes_reference(controller)

    def run(self, duration: float) -> RuntimeRun:
        """Run for ``duration`` seconds (duration·rate ticks), or until the watchdog, a
        signal, an error or the log stops it; the result and the log's end say which. On the
        real clock the loop, its watchdog and its log's writer run under SCHED_FIFO where the
        system allows it (:func:`_realtime`; the timing table's "scheduling" says which)."""
        duration = nonnegative("duration", duration, "s")
        realtime = (_realtime(REALTIME_PRIORITY) if isinstance(self.clock, RealClock)
                    else contextlib.nullcontext("virtual clock"))
        with realtime as scheduling:  # the log's writer too: one holding the GIL is waited on
            result = self._run(duration)
        result.summary["scheduling"] = scheduling
        return result

    def _run(self, duration: float) -> RuntimeRun:
        N = round(duration * self.rate)  # validated by run
        ref = self.reference
        self._r = (None if ref is None or callable(ref)
                   else reference_ticks(ref, N, self.dt, self.reference_names))
        backend = self.backend
        record = _Record(N, round(self.window * self.rate), tuple(backend.channels),
                         truth=isinstance(backend, SimulatedPlant), n=len(self.names), m=self.m,
                         reference=self.reference_names if ref is not None else (),
                         innovations=self._innovations(len(backend.channels)))
        log = self._open_log(record)
        bounds = backend.bounds()
        self._warm_up(bounds, len(record.channels))
        backend.start()
        # the tick resets the controller and the estimator: after the warm-up's steps
        tick = Tick(self.controller, self.estimator, bounds, self.dt, self.x0[np.newaxis],
                    n=len(self.names), m=self.m)
        loop = _Loop(tick, record, log, self.controller)
        loop.watchdog = self.watchdog
        guard = _Guard(self, backend) if isinstance(self.clock, RealClock) else None
        status, reason = "completed", f"ran the full {duration:g} s"
        failure: BaseException | None = None
        collecting = gc.isenabled()
        with _Signals(backend) as signals:
            self._signals = signals
            try:
                gc.disable()  # no collector pause inside a period; collected after the run
                t0 = self.clock.now()
                loop.previous = t0
                if guard is not None:
                    guard.start(t0)
                for k in range(N):
                    why = self._tick(k, t0 + k * self.dt, loop, guard)
                    if signals.received is not None:
                        break
                    if why is not None:
                        status, reason = loop.why_status, why
                        loop.stop(k, why, backend, self.dt)
                        break
            except BaseException as error:  # a driver's or a block's: said, then raised
                failure = error
                status, reason = "error", (f"{type(error).__name__} at tick {loop.done} "
                                           f"(t = {loop.done * self.dt:.3f} s): {error}; "
                                           "motors stopped")
            finally:
                if collecting:
                    gc.enable()
                if guard is not None:
                    guard.stop()
                try:
                    backend.stop_motors()
                except Exception as error:  # said in the reason, and raised
                    failure = failure or error
                    status, reason = "error", (f"stopping the motors failed: "
                                               f"{type(error).__name__}: {error}")
        status, reason = self._ending(status, reason, signals.received, loop.done, duration)
        log_error = loop.log_lost
        if log is not None:
            log.event({"kind": "end", "ticks": loop.done, "status": status, "reason": reason,
                       **({"signal": signals.received, **signals.times}
                          if signals.received else {})})
            log.close()
            log_error = log.error
            if log_error is not None and status == "completed":
                status, reason = "telemetry", (f"ran the full {duration:g} s, but the log is "
                                               f"incomplete: {log_error}")
        result = record.result(self.rate, loop.done, loop.events, reason, status,
                               signals.received, log_error)
        if failure is not None:
            raise failure
        return result

    def _open_log(self, record: _Record) -> TelemetryLog | None:
        """The telemetry log the run writes, if it writes one."""
        if self.log_path is None:
            return None
        return TelemetryLog(self.log_path, record.columns,
                            {"rate": self.rate, "channels": list(record.channels),
                             "command_source": command_source(self.reference), **self.meta},
                            block_rows=self.block_rows,
                            backlog=None if isinstance(self.clock, RealClock) else VIRTUAL_BACKLOG)

    def _ending(self, status: str, reason: str, received: int | None, done: int,
                duration: float) -> tuple[str, str]:
        """How the run ended, said: a signal that stopped it, a safety layer that held the
        motors off at the end of a completed run, or as it was."""
        if received is not None and status != "error":
            name = signal.Signals(received).name
            return "signal", (f"stopped by {name} (signal {received}) at t = "
                              f"{done * self.dt:.3f} s; motors stopped")
        if (status == "completed" and isinstance(self.controller, Guarded)
                and self.controller.tripped):
            trips = [e for e in self.controller.events if e.kind == "trip"]
            cause = f" ({trips[-1].reason})" if trips else ""
            return "cut-off", (f"the safety layer held the motors off at the end{cause}; ran "
                               f"the full {duration:g} s")
        return status, reason

    def _tick(self, k: int, deadline: float, loop: _Loop, guard: _Guard | None) -> str | None:
        """Tick k, as the simulator's: None, or why the motors must stop."""
        backend, dt, rec = self.backend, self.dt, loop.record
        self.clock.sleep_until(deadline)
        if self._signals.received is not None:  # the handler stopped the motors
            return None
        i = rec.start(k)
        start = self.clock.now()
        rec.late[i], rec.period[i] = start - deadline, start - loop.previous
        loop.previous = start
        if guard is not None and guard.tripped is not None:
            return guard.tripped
        if rec.late[i] > self.watchdog.max_late * dt:
            return (f"cycle overrun: tick {k} started {rec.late[i] * 1e3:.2f} ms after its "
                    f"deadline (limit {self.watchdog.max_late:g} periods = "
                    f"{self.watchdog.max_late * dt * 1e3:.2f} ms); motors stopped")
        if rec.x_true is not None:
            assert isinstance(backend, SimulatedPlant)
            rec.x_true[i] = backend.state
        r = (self._r[k] if self._r is not None else None if self.reference is None
             else reference_at(self.reference, k, dt, self.reference_names))
        wanted = self._take_gains() if self._take_gains is not None else None
        if wanted is not None:  # new gains from the live source
            loop.event(self._retune(k, *wanted))
        decided = run_tick(k, loop.tick, backend, check_sensors=loop.check_sensors,
                           stages=rec.stages, r=r, at=i)
        if rec.r is not None and r is not None:  # the command this tick ran on, logged
            rec.r[i] = r
            if isinstance(self.reference, TimesOut) and self.reference.timed_out:
                rec.flags[i] = int(rec.flags[i]) | FLAG_COMMAND_TIMEOUT
        rec.y[i] = decided.y
        if decided.stop is not None:
            if decided.stopped_in == "sense":  # the sensor timeout: nothing was estimated
                return decided.stop
            loop.done = k + 1
            rec.x_hat[i], rec.u_cmd[i] = decided.x_hat[0], decided.u_cmd[0]
            return f"{decided.stop}; motors stopped"
        rec.x_hat[i], rec.u_cmd[i], rec.u_applied[i] = (decided.x_hat[0], decided.u_cmd[0],
                                                        decided.applied[0])
        if rec.innovation is not None:
            rec.innovation[i] = self.estimator.diagnostics()["innovation"]
        self.latest = (k * dt, decided.x_hat[0], decided.voltage)
        if guard is not None:
            guard.kick(self.clock.now())
        loop.safety(k)
        if loop.log is not None:
            s4 = time.perf_counter()
            terminal = (self.backend.battery_terminal()  # with the sag
                        if isinstance(self.backend, ReadsTerminal) else decided.voltage)
            loop.log.row(rec.row(k, dt, terminal))
            rec.stages["log"][i] = time.perf_counter() - s4
            if loop.log.error is not None and loop.log_lost is None:
                loop.log_lost = loop.log.error
                loop.event({"kind": "telemetry", "tick": k, "time": k * dt,
                            "reason": loop.log.error})
                if self.on_log_failure == "stop":
                    loop.done = k + 1
                    loop.why_status = "telemetry"
                    return f"{loop.log.error} at t = {k * dt:.3f} s; motors stopped"
        loop.done = k + 1
        return backend.health()

    def _innovations(self, channels: int) -> bool:
        """Whether the estimator gives an innovation a channel (the Kalman filters'
        ``diagnostics()``): then the log keeps it (the studio's live view plots it)."""
        diagnostics = getattr(self.estimator, "diagnostics", None)
        if diagnostics is None:
            return False
        try:
            innovation = diagnostics().get("innovation")
        except Exception:  # an estimator's own diagnostics: none rather than a failed run
            return False
        return innovation is not None and np.shape(innovation) == (channels,)

    def _retune(self, k: int, K: FloatArray, ramp: float) -> dict[str, Any]:
        """Hand new gains to the controller that takes them (the first under the safety
        layer and the PWM mapper with a ``retune``), reached over ``ramp`` s; the event that
        says so, or why they were refused."""
        event: dict[str, Any] = {"kind": "gains", "tick": k, "time": k * self.dt,
                                 "reason": f"new gains, reached over {ramp:g} s",
                                 "ramp": ramp, "K": K.tolist()}
        block = retunable(self.controller)
        if block is None:
            return {**event, "kind": "gains refused",
                    "reason": "this controller takes no new gains while it runs"}
        try:
            block.retune(K, max(1, round(ramp / self.dt)))
        except ParameterError as error:
            return {**event, "kind": "gains refused", "reason": str(error)}
        return event

    def _warm_up(self, bounds: Any, ny: int) -> None:
        """One step of the estimator and the controller before the clock starts (compiled
        code compiles on its first call); both are reset afterwards."""
        if self.estimator is not None:
            self.estimator.reset(self.x0.copy())
            nominal = np.zeros(ny)
            nominal[1] = 9.81  # at rest upright: a_up = g
            self.estimator.step(nominal, 0.0, self.dt)
        self.controller.step(self.x0[np.newaxis], self.dt, bounds)


REALTIME_PRIORITY = 50
"""The real-time loop's SCHED_FIFO priority (1–99): above every ordinary process, below the
kernel's own threaded interrupts (50 by default on PREEMPT_RT), as ROS 2's and LinuxCNC's
control loops run."""


@contextlib.contextmanager
def _realtime(priority: int) -> Iterator[str]:
    """The calling thread (and the threads it starts: the watchdog) under SCHED_FIFO at
    ``priority`` while inside, where the system allows it (root, CAP_SYS_NICE or an rtprio
    limit); what it got, for the timing table. Under the ordinary scheduler a busy machine
    delays a tick by its time slices (measured: 11–17 ms with both cores busy, tripping the
    watchdog of a 200 Hz loop 2 times in 10); a FIFO thread runs as soon as it wakes, and it
    sleeps each period, so it never holds a core. The kernel's real-time throttling (95% by
    default) bounds it even so."""
    if not hasattr(os, "sched_setscheduler"):
        yield "ordinary (no real-time scheduling on this system)"
        return
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:  # not permitted: the loop runs, said in its timing table
        yield (f"ordinary (real-time not permitted: {error.strerror or error}; run as root, "
               "or give the user CAP_SYS_NICE or an rtprio limit)")
        return
    try:
        yield f"SCHED_FIFO {priority}"
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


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
        self.why_status = "stopped"  # the end status of a stop the tick reports
        self.log_lost: str | None = None  # the log's failure, once seen
        self.events: list[dict[str, Any]] = []
        self._safety_seen = 0

    def check_sensors(self, k: int, y: FloatArray) -> str | None:
        """Flag a tick without an IMU reading; stop after ``sensor_timeout`` of them."""
        rec = self.record
        if all(math.isfinite(y[i]) for i in rec.imu):
            self.last_imu = k
            return None
        rec.flags[k % rec.W] += FLAG_IMU_MISSING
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
            self.record.flags[k % self.record.W] += FLAG_SAFETY_OFF


class _Signals:
    """SIGINT, SIGTERM and SIGHUP during a run: the handler stops the motors at once (within
    the period it arrives in, whatever the loop is doing) and the loop ends at its next step.
    Installed in the main thread only (Python delivers signals there); the handlers that were
    there before are put back after the run."""

    CAUGHT = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self, backend: Backend) -> None:
        self.backend = backend
        self.received: int | None = None
        self.times: dict[str, float] = {}  # wall-clock: when it came, when the motors were off
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for number in self.CAUGHT:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)

    def _handle(self, number: int, frame: Any) -> None:
        if self.received is None:
            self.received = number
            self.times["signal_at"] = time.time()
            self.backend.stop_motors()
            self.times["motors_off_at"] = time.time()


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
