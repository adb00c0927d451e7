"""The closed loop with the microcontroller in it: the exported sketch, built as the IDE builds
it, on simavr at the board's clock, in lock-step with upright's nonlinear plant.

Every slice (:data:`SLICE` s of the AVR's cycles) the host

1. sets the MPU-6050's sample registers from the simulated robot through upright's sensor
   model (noise, bias, LSB, the registers' int16 range), as raw counts on the axes the
   ``[hardware]`` mounting names (the part's registers refresh at its 1 kHz);
2. turns each wheel's true angle into the encoder's channels, edge by edge, on the pins the
   sketch reads (their interrupts count them; the right wheel mirrored);
3. puts the battery's terminal voltage through the divider on the analog pin;
4. runs the AVR for the slice, then reads the duty from the H-bridge's pins as the sketch left
   them (the direction pins' levels, the PWM timer's compare register or the pin's level
   where analogWrite switched the timer off), and holds it over the next slice on the plant.

The firmware is the user's sketch with ``-DUP_PIL``: four writes to GPIOR0 (a register the
Arduino core never uses) mark the loop's phases for the cycle count, and the step's inputs
and outputs are kept in globals the host reads; nothing else differs. The stack is painted
before the first instruction and read back at the end. Simulated time is the AVR's cycle
count, so ``micros()`` and the sketch's deadlines are exact.

The same step, compiled for the host in double precision (``export --target c``), is fed the
very inputs the AVR's step read, tick by tick: the float-on-AVR against double difference in
duty and estimated tilt is measured on identical inputs. The closed loop's true tilt is also
compared with ``upright simulate``'s run of the design (its own noise draws and timing)."""

from __future__ import annotations

import bisect
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from upright.config.build import DesignConfig
from upright.errors import ConfigError
from upright.pil.build import Firmware, Pin, build_sketch, pin_map
from upright.pil.twin import SLICE, HostStep, Rig, Timeline
from upright.pil.twin import twin as twin_run

__all__ = ["SLICE", "PilRun", "run_pil"]

EDGE_CYCLES = 400
"""AVR cycles between two encoder edges the host makes in one slice (an edge's interrupt
takes about 200)."""
TIMER_REGISTERS = {"0A": (0x44, 7, 0x47), "0B": (0x44, 5, 0x48), "1A": (0x80, 7, 0x88),
                   "1B": (0x80, 5, 0x8A), "2A": (0xB0, 7, 0xB3), "2B": (0xB0, 5, 0xB4)}
"""Timer → (TCCRnA's data address, its COMnx1 bit, OCRnx's address; the low byte of Timer 1's
16-bit register, which the core runs 8-bit): the same on the ATmega328P and the 2560."""
QUADRATURE = ((0, 0), (1, 0), (1, 1), (0, 1))
"""The channels (A, B) at count mod 4: forward, A leads B."""


@dataclass
class PilRun:
    """One processor-in-the-loop run (see the module docstring): the firmware's size, the
    stack, the cycles of each tick's step and whole loop iteration, the ticks, the plant's
    true trajectory and the applied duty every slice, the telemetry parsed, and the replay's
    difference against double precision."""

    firmware: Firmware
    period_cycles: int
    step_cycles: np.ndarray
    loop_cycles: np.ndarray
    late: int
    missed: int
    stack_used: int
    stack_headroom: int
    t: np.ndarray
    theta: np.ndarray
    duty: np.ndarray
    telemetry: list[list[float]]
    telemetry_columns: list[str]
    register_writes: list[tuple[int, int]]
    duty_error: float = math.nan
    tilt_error: float = math.nan
    stopped_at: float | None = None
    fell_at: float | None = None
    timeline: Any = None
    lines: list[str] = field(default_factory=list)
    twin_theta: np.ndarray | None = None
    twin_duty: np.ndarray | None = None
    twin_tilt_gap: float = math.nan
    twin_duty_gap: float = math.nan
    twin_flips: int = 0
    crashed_at: float | None = None
    latency: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def result(self) -> Any:
        """The closed loop as a :class:`~upright.sim.SimResult` (the true state and the applied
        duty every slice; the ticks' commands from the AVR's step), for upright's metrics."""
        from upright.sim.results import SimResult

        n = self.t.size
        steps = np.asarray(self.timeline.steps if self.timeline is not None else [])
        ticks = np.arange(steps.size) * self.period_cycles / self.firmware.board.f_cpu
        keep = ticks <= (self.t[-1] if n else 0.0)
        steps, ticks = steps[keep], ticks[keep]
        fell = self.fell_at is not None
        return SimResult(
            t=self.t, x=self.x, u=self.duty.reshape(-1, 1), tk=ticks,
            x_hat=np.full((ticks.size, 4), np.nan), u_cmd=steps.reshape(-1, 1),
            u_held=np.clip(steps, -1.0, 1.0).reshape(-1, 1), fell=fell,
            fell_at=self.fell_at, status="fell" if fell else "ok",
            reason=(f"fell at t = {self.fell_at:.3f} s" if fell else "ran to the end"),
            meta={"force_limit": 1.0, "engine": "pil", "input": "duty"})

    def cycles(self, which: str = "step") -> dict[str, float]:
        """min, median, max of the step's (or the loop's) cycles, and the max as % of the
        period."""
        values = self.step_cycles if which == "step" else self.loop_cycles
        if values.size == 0:
            return {"min": math.nan, "median": math.nan, "max": math.nan, "percent": math.nan}
        return {"min": float(values.min()), "median": float(np.median(values)),
                "max": float(values.max()),
                "percent": float(100.0 * values.max() / self.period_cycles)}

    @property
    def fits(self) -> bool:
        """The firmware fits the board and the loop its period, with stack to spare."""
        return (self.firmware.fits and self.late == 0 and self.missed == 0
                and self.stack_headroom > 0 and self.loop_cycles.size > 0
                and self.crashed_at is None)


def _duty(mcu: Any, pins: dict[int, Pin], motor: tuple[int, int, int]) -> float:
    forward, backward, pwm = (pins[p] for p in motor)
    ahead = mcu.level(forward.port, forward.bit)
    back = mcu.level(backward.port, backward.bit)
    timer = pwm.timer
    if timer not in TIMER_REGISTERS:
        raise ConfigError(f"pil: the PWM pin's timer {timer} is not read (timers 0–2 are)")
    control, bit, compare = TIMER_REGISTERS[timer]
    if mcu.data(control) & (1 << bit):  # the timer drives the pin
        level = mcu.data(compare) / 255.0
    else:  # analogWrite(0) or (255): a plain output
        level = float(mcu.level(pwm.port, pwm.bit))
    direction = (1.0 if ahead and not back else -1.0 if back and not ahead else 0.0)
    return float(direction * level)


def _floats(mcu: Any, address: int, count: int) -> list[float]:
    data = bytes(mcu.data(address + i) for i in range(4 * count))
    return list(struct.unpack(f"<{count}f", data))


class _Marks:
    """The firmware's marks as they come (its phase, its cycle): each tick's step's and
    loop's cycles, the ticks late and missed, where it stopped returning before its step,
    the slices of its inputs and outputs; with a ``replay``, the host's double step on the
    inputs the chip read, and how far the chip's float outputs are from it."""

    def __init__(self, mcu: Any, symbols: dict[str, int], rig: Rig, replay: Any,
                 timeline: Timeline, period: int, f_cpu: int, per_slice: int) -> None:
        self.mcu, self.symbols, self.rig, self.replay = mcu, symbols, rig, replay
        self.timeline, self.period, self.f_cpu, self.per_slice = (timeline, period, f_cpu,
                                                                  per_slice)
        self.origin = 0
        self.last_one: int | None = None
        self.tick: dict[int, int] = {}
        self.late = self.missed = 0
        self.stopped_at: float | None = None
        self.step_cycles: list[int] = []
        self.loop_cycles: list[int] = []
        self.out_cycles: list[int] = []  # each tick's duty on the pins (mark 5)
        self.duty_errors: list[float] = []
        self.tilt_errors: list[float] = []

    def handle(self, value: int, at: int) -> None:
        """One mark: ``value`` the phase (1 the tick's start … 5 its duty out), ``at`` its
        cycle."""
        here = (at - self.origin) // self.per_slice
        if value == 1:
            if self.last_one is not None and self.last_one != at:
                if at - self.last_one > 1.5 * self.period:
                    self.missed += round((at - self.last_one) / self.period) - 1
                if 4 not in self.tick and self.stopped_at is None:
                    # the tick returned before its step: the sketch stopped
                    self.stopped_at = max(0.0, (self.last_one - self.origin) / self.f_cpu)
            self.last_one = at
            self.tick = {}
        self.tick[value] = at
        if value == 2:
            self.timeline.inputs.append(here)
        elif value == 5:
            self.timeline.outputs.append(here)
            self.out_cycles.append(at)
        elif value == 3 and 2 in self.tick:
            self._stepped(at - self.tick[2])
        elif value == 4 and 1 in self.tick:
            work = at - self.tick[1]
            self.loop_cycles.append(work)
            if work > self.period:
                self.late += 1

    def _stepped(self, cycles: int) -> None:
        self.step_cycles.append(cycles)
        if cycles > self.period:
            self.late += 1  # the step alone outlasts the period
        if self.replay is None:
            return
        mcu, symbols = self.mcu, self.symbols
        seen = _floats(mcu, symbols["up_pil_y"], len(self.rig.suite.channels))
        volts = _floats(mcu, symbols["up_pil_battery"], 1)[0]
        out = _floats(mcu, symbols["up_pil_out"], 2)
        self.timeline.seen.append(seen)
        self.timeline.steps.append(out[0])
        double = self.replay.step([float(v) for v in seen], float(volts))
        self.duty_errors.append(abs(double[0] - out[0]))
        self.tilt_errors.append(abs(double[1] - out[1]))


def run_pil(config: DesignConfig, folder: Path, *, board: str | None = None,
            controller: str = "lqr", estimator: str = "steady_kalman",
            duration: float | None = None, imu_gone_at: float | None = None,
            wedged: bool = False, compare: bool = True, retune: bool = False,
            serial: tuple[float, bytes] | None = None) -> PilRun:
    """Export, build and run the sketch on the simulated board in closed loop with the plant
    for ``duration`` s of its loop (default the scenario's), after its start-up (the gyro's
    calibration, the robot held still); ``imu_gone_at`` (s into the loop; < 0: from
    power-on): the MPU-6050 stops answering on the bus then (``wedged``: it answers its
    address and then holds the bus, sending nothing). With ``compare``, the replay on
    identical inputs and the double-precision twin (:func:`upright.pil.twin.twin`) run too.
    ``retune``: the sketch exported with ``--retune`` (what its gains line costs on the chip);
    ``serial``: (s into the loop, bytes) sent to its serial port then (a gains line).
    Files go under ``folder``."""
    from upright.export import export, sketch_wiring
    from upright.pil.harness import Mcu

    if config.turning:
        raise ConfigError("pil: the robot that turns is not run in the loop yet (the "
                          "balancing two-wheeler is)")
    scenario = config.scenario
    assert config.tables is not None and scenario is not None
    if config.drive is None:
        raise ConfigError("pil: a robot with motors ([motor], [battery]): the sketch drives "
                          "an H-bridge")
    wiring = sketch_wiring(config, board)
    export(config, "arduino", folder / "export", controller=controller, estimator=estimator,
           board=wiring.board.name, retune=retune)
    firmware = build_sketch(folder / "export" / "upright_robot", wiring.board,
                            folder / "build", pil=True)
    length = scenario.duration if duration is None else duration
    rig = Rig(config, length)
    f_cpu = wiring.board.f_cpu
    replay = (HostStep(config, controller, estimator, folder / "host") if compare else None)
    timeline = Timeline()
    with Mcu(firmware.elf, wiring.board.mcu, f_cpu, rig.address, firmware.data_end) as mcu:
        marks = _Marks(mcu, firmware.symbols, rig, replay, timeline,
                       round(f_cpu / scenario.rate), f_cpu, round(SLICE * f_cpu))
        loop = _Closed(mcu, rig, wiring, marks, timeline)
        loop.serial = serial
        crashed_at = loop.start_up(imu_gone_at, wedged)
        ticks = round(length / SLICE) if crashed_at is None else 0
        fell_at, crashed = loop.run(ticks, imu_gone_at, wedged)
        crashed_at = crashed if crashed_at is None else crashed_at
        low, ramend = mcu.stack_low(), mcu.ramend
        writes = mcu.register_writes()
        text = mcu.uart().decode("ascii", errors="replace")
    run = _result(firmware, marks, loop, text, low, ramend, writes, fell_at, crashed_at)
    if compare and fell_at is None and marks.stopped_at is None and crashed_at is None:
        _compare_twin(run, config, controller, estimator, folder, length, timeline, wiring,
                      len(loop.ts))
    return run


class _Closed:
    """The chip in the loop with the plant: the part's registers refreshed at its 1 kHz, the
    encoders' edges on the pins, the battery on the ADC, the duty read off the pins."""

    def __init__(self, mcu: Any, rig: Rig, wiring: Any, marks: _Marks,
                 timeline: Timeline) -> None:
        self.mcu, self.rig, self.wiring, self.marks, self.timeline = (mcu, rig, wiring, marks,
                                                                       timeline)
        self.backend = rig.backend
        self.pins = pin_map(wiring.board)
        self.per_slice = marks.per_slice
        self.encoders = [(self.pins[wiring.left_encoder[0]], self.pins[wiring.left_encoder[1]],
                          1),
                         (self.pins[wiring.right_encoder[0]],
                          self.pins[wiring.right_encoder[1]], -1)]
        zero = rig.count()  # the wheel where it is at power-on: the sketch's counters start at 0
        self.counts = [zero, -zero]
        self.serial: tuple[float, bytes] | None = None  # a line the host sends, and when
        self.updates: list[int] = []  # the cycles at which the part's sample registers refreshed
        self.read_cycles: list[int] = []  # each tick's burst read
        self.ts: list[float] = []
        self.states: list[np.ndarray] = []
        self.duties: list[float] = []

    def battery(self, volts: float | None) -> None:
        wiring = self.wiring
        if wiring.battery_divider > 0 and volts is not None:
            self.mcu.adc(wiring.battery_pin, min(volts / wiring.battery_divider, 5.0))

    def start_up(self, imu_gone_at: float | None, wedged: bool) -> float | None:
        """Power-on to the loop's first tick: the robot held still at x0 while the sketch
        resets the part and calibrates its gyro (the first tick's mark starts the plant);
        where its CPU stopped (s before the loop), or None."""
        mcu, backend, timeline, per_slice = self.mcu, self.backend, self.timeline, self.per_slice
        if imu_gone_at is not None and imu_gone_at < 0:
            mcu.imu_absent(True, wedged=wedged)  # no part on the bus from power-on
        for (a, b, _), count in zip(self.encoders, self.counts, strict=True):
            mcu.pin(a.port, a.bit, QUADRATURE[count % 4][0])
            mcu.pin(b.port, b.bit, QUADRATURE[count % 4][1])
        marks: list[tuple[int, int]] = []
        slices = 0
        crashed_at = None
        while not any(v == 1 for v, _ in marks):
            y = backend.sense(0)
            if slices % 2 == 0:
                mcu.set_registers(0x3B, struct.pack(">7h", *self.rig.words(y)))
                self.updates.append(slices * per_slice)
            self.battery(backend.battery_terminal())
            slices += 1
            if mcu.run_until(slices * per_slice) >= 5:
                crashed_at = -slices * SLICE  # in its start-up
                break
            marks += mcu.marks()
            began = next((c for v, c in marks if v == 1), None)
            for cycle, data in mcu.reads():  # the calibration's, then the first tick's
                if began is None or cycle < began:
                    timeline.bias_raw.append(data)
                else:
                    timeline.reads.append((-1, data))
                    self.read_cycles.append(cycle)
            if slices * SLICE > 10.0:
                raise ConfigError("pil: the sketch's loop did not start within 10 s of "
                                  "simulated time")
        start = next((c for v, c in marks if v == 1), 0)
        self.origin = self.marks.origin = slices * per_slice
        timeline.setup_slices = slices
        for value, at in marks:  # the first tick's marks in the start-up's last slice
            if at >= start:
                self.marks.handle(value, at)
        return crashed_at

    def run(self, ticks: int, imu_gone_at: float | None, wedged: bool
            ) -> tuple[float | None, float | None]:
        """The loop's ticks, a slice each; where the robot fell and where the CPU stopped."""
        mcu, backend, origin, per_slice = self.mcu, self.backend, self.origin, self.per_slice
        duty = 0.0
        for k in range(ticks):
            if self.serial is not None and k * SLICE >= self.serial[0]:
                mcu.uart_in(self.serial[1])  # the host's line, at its time
                self.serial = None
            if backend.health() is not None:
                return k * SLICE, None
            y = backend.sense(k)
            if k % 2 == 0:  # the part's registers refresh at its 1 kHz
                mcu.set_registers(0x3B, struct.pack(">7h", *self.rig.words(y)))
                self.updates.append(origin + k * per_slice)
            self.battery(backend.battery_terminal())
            self._encoders(origin + k * per_slice, origin + (k + 1) * per_slice - 1)
            if mcu.run_until(origin + (k + 1) * per_slice) >= 5:
                return None, k * SLICE  # the CPU stopped: a wild jump, a stack overflow
            if imu_gone_at is not None and k * SLICE >= imu_gone_at:
                mcu.imu_absent(True, wedged=wedged)
            for c, d in mcu.reads():
                self.timeline.reads.append(((c - origin) // per_slice, d))
                self.read_cycles.append(c)
            for value, at in mcu.marks():
                self.marks.handle(value, at)
            backend.actuate(k, np.array([[duty]]))  # what the pins said at the slice's start
            self.ts.append(k * SLICE)
            self.states.append(backend.state)
            self.duties.append(duty)
            wiring = self.wiring
            duty = 0.5 * (_duty(mcu, self.pins, wiring.left_motor)
                          - _duty(mcu, self.pins, wiring.right_motor))
        return None, None

    def _encoders(self, cycle: int, limit: int) -> None:
        """The wheels' counts to where the plant has them, an edge at a time on the pins."""
        target = self.rig.count()
        for index, (a, b, sign) in enumerate(self.encoders):
            want = sign * target
            while self.counts[index] != want:
                self.counts[index] += 1 if want > self.counts[index] else -1
                level_a, level_b = QUADRATURE[self.counts[index] % 4]
                self.mcu.pin(a.port, a.bit, level_a)
                self.mcu.pin(b.port, b.bit, level_b)
                cycle += EDGE_CYCLES
                self.mcu.run_until(min(cycle, limit))

    def latency(self, f_cpu: int) -> np.ndarray:
        """From the sample each tick read (its registers' refresh) to its duty out (s)."""
        found = []
        for read, sent in zip(self.read_cycles, self.marks.out_cycles, strict=False):
            at = bisect.bisect_right(self.updates, read) - 1
            if at >= 0 and sent > read:
                found.append((sent - self.updates[at]) / f_cpu)
        return np.asarray(found)


def _result(firmware: Firmware, marks: _Marks, loop: _Closed, text: str, low: int,
            ramend: int, writes: list[tuple[int, int]], fell_at: float | None,
            crashed_at: float | None) -> PilRun:
    from upright.export.arduino import telemetry_row

    lines = [line.strip() for line in text.splitlines() if line.strip()]
    header = next((i for i, line in enumerate(lines) if line.startswith("t,")), None)
    columns = lines[header].split(",") if header is not None else []
    rows = ([row for row in (telemetry_row(line, len(columns)) for line in lines[header + 1:])
             if row is not None] if header is not None else [])
    x = np.asarray(loop.states).reshape(-1, 4)  # the true state every slice
    return PilRun(firmware=firmware, period_cycles=marks.period,
                  step_cycles=np.asarray(marks.step_cycles, dtype=np.float64),
                  loop_cycles=np.asarray(marks.loop_cycles, dtype=np.float64),
                  late=marks.late, missed=marks.missed,
                  stack_used=ramend - low + 1 if low > 0 else 0,
                  stack_headroom=(low - firmware.data_end) if low > 0 else 0,
                  t=np.asarray(loop.ts), theta=x[:, 2], duty=np.asarray(loop.duties),
                  telemetry=rows, telemetry_columns=columns, register_writes=writes,
                  duty_error=max(marks.duty_errors, default=math.nan),
                  tilt_error=max(marks.tilt_errors, default=math.nan),
                  stopped_at=marks.stopped_at, fell_at=fell_at, timeline=loop.timeline,
                  lines=lines, crashed_at=crashed_at, latency=loop.latency(marks.f_cpu), x=x)


def _compare_twin(run: PilRun, config: DesignConfig, controller: str, estimator: str,
                  folder: Path, length: float, timeline: Timeline, wiring: Any,
                  slices: int) -> None:
    """The double-precision twin on the chip's timeline (:func:`upright.pil.twin.twin`),
    and how far the chip's run is from it."""
    twin = twin_run(config, controller, estimator, folder / "twin", rig_length=length,
                    timeline=timeline, wiring=wiring, slices=slices)
    run.twin_theta, run.twin_duty = twin
    run.twin_tilt_gap = float(np.abs(twin[0] - run.theta).max())
    n = min(len(timeline.steps), len(timeline.twin_steps))
    avr, host = np.asarray(timeline.steps[:n]), np.asarray(timeline.twin_steps[:n])
    same = np.sign(avr) == np.sign(host)
    # where the two commands fall either side of zero, the PWM mapper's friction step (its
    # ±τ_c duty) puts them a whole step apart: counted, not measured as a gap
    run.twin_flips = int(np.count_nonzero(~same))
    run.twin_duty_gap = float(np.abs(avr - host)[same].max(initial=0.0))
