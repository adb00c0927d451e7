"""What the simulated AVR is wired to, and its double-precision twin: the robot stepped a
slice at a time with the MPU-6050's registers and the encoders' counts drawn from it
(:class:`Rig`), what the AVR did when (:class:`Timeline`), the design's step compiled for the
host in double (:class:`HostStep`), and the same closed loop with that step in the AVR's
place (:func:`twin`)."""

from __future__ import annotations

import ctypes
import math
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from upright.config.build import DesignConfig
from upright.errors import ConfigError

__all__ = ["ACCEL_G", "SLICE", "HostStep", "Rig", "Timeline", "raw_count", "twin"]

SLICE = 0.0005
"""s of AVR cycles between two exchanges with the plant (the duty's extra hold: at most
this, half of it on average)."""
ACCEL_G = 9.80665


def raw_count(value: float, lsb: float) -> int:
    return int(min(max(round(value / lsb), -32768), 32767))


class HostStep:
    """The design's step compiled for the host in double precision (``export --target c``)."""

    def __init__(self, config: DesignConfig, controller: str, estimator: str,
                 folder: Path) -> None:
        from upright.export import export

        export(config, "c", folder, controller=controller, estimator=estimator,
               precision="double")
        library = folder / "libloop.so"
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(library),
                        str(folder / "upright_loop.c"), "-lm"], check=True, capture_output=True)
        self.lib = ctypes.CDLL(str(library))
        self.lib.up_state_size.restype = ctypes.c_ulong
        self.state = ctypes.create_string_buffer(int(self.lib.up_state_size()))
        self.lib.up_step.restype = ctypes.c_double
        self.lib.up_step.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double),
                                     ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
        self.lib.up_reset.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self.lib.up_reset(self.state, None)
        self.x_hat = (ctypes.c_double * 4)()

    def step(self, y: list[float], battery: float) -> tuple[float, float]:
        values = (ctypes.c_double * len(y))(*y)
        duty = float(self.lib.up_step(self.state, values, battery, self.x_hat))
        return duty, float(self.x_hat[2])


@dataclass
class Timeline:
    """When the AVR did what, in slices from the loop's start: each tick's burst read of the
    sample registers, its step's inputs read (mark 2) and its duty on the pins (mark 5)."""

    setup_slices: int = 0
    bias_raw: list[bytes] = field(default_factory=list)
    reads: list[tuple[int, bytes]] = field(default_factory=list)
    inputs: list[int] = field(default_factory=list)
    outputs: list[int] = field(default_factory=list)
    seen: list[list[float]] = field(default_factory=list)
    steps: list[float] = field(default_factory=list)
    twin_seen: list[list[float]] = field(default_factory=list)
    twin_steps: list[float] = field(default_factory=list)


class Rig:
    """What the AVR is wired to in the simulation: the robot (a SimulatedBackend stepped at
    :data:`SLICE`), the MPU-6050's registers and the encoders' counts from it."""

    def __init__(self, config: DesignConfig, length: float) -> None:
        from upright.config.runtime import HardwareTable
        from upright.runtime.simulated import SimulatedBackend

        tables, scenario = config.tables, config.scenario
        assert tables is not None and scenario is not None
        mounting = tables.hardware or HardwareTable()
        self.axes = {name: ("xyz".index(getattr(mounting, name)[1]),
                            1.0 if getattr(mounting, name)[0] == "+" else -1.0)
                     for name in ("forward_axis", "up_axis", "pitch_axis")}
        self.address = mounting.imu_address
        suite = config.sensors(default=True)
        if suite is None or suite.encoder is None or suite.imu is None:
            raise ConfigError("pil: the sketch reads an MPU-6050 and wheel encoders: "
                              "[sensors.imu] and [sensors.encoder]")
        self.suite, self.encoder = suite, suite.encoder
        self.accel_lsb, self.gyro_lsb = suite.imu.accel.lsb, suite.imu.gyro.lsb
        self.per_turn = self.encoder.counts_per_rev * self.encoder.gear_ratio  # every edge
        self.backend = SimulatedBackend(config.robot, suite, x0=scenario.x0, rate=1.0 / SLICE,
                                        duration=length, substeps=1, actuator=config.actuator,
                                        disturbances=[d for d in scenario.disturbances
                                                      if d.start < length],
                                        seed=config.seed,
                                        tilt_limit=config.tilt_limit)

    def words(self, y: np.ndarray) -> list[int]:
        """The seven sample registers (accel x y z, temperature, gyro x y z) as counts."""
        accel, gyro = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        axis, sign = self.axes["forward_axis"]
        accel[axis] = y[0] * sign
        axis, sign = self.axes["up_axis"]
        accel[axis] = y[1] * sign
        axis, sign = self.axes["pitch_axis"]
        gyro[axis] = y[2] * sign
        return ([raw_count(v, self.accel_lsb) for v in accel] + [0]
                + [raw_count(v, self.gyro_lsb) for v in gyro])

    def count(self) -> int:
        """The wheel's count on every edge now (the true angle, floored)."""
        state = self.backend.state
        angle = state[0] / self.encoder.wheel_radius + state[2]
        return math.floor(float(angle) * self.per_turn / (2 * math.pi))


def twin(config: DesignConfig, controller: str, estimator: str, folder: Path, *,
          rig_length: float, timeline: Timeline, wiring: Any,
          slices: int) -> tuple[np.ndarray, np.ndarray]:
    """The same closed loop with the step in double precision on the host in the AVR's place:
    the same robot and noise draws (the same seed, sensed at the same slices), each tick's
    inputs taken when the AVR took them (the sample registers at its burst read, the counts
    and the battery at its mark 2), its duty quantised as the sketch's PWM does and put on
    the plant when the AVR's was (the slice after its mark 5). What differs from the AVR's
    run is float against double, nothing else: the true tilt and the applied duty, a slice
    each."""
    rig = Rig(config, rig_length)
    backend = rig.backend
    host = HostStep(config, controller, estimator, folder)
    registers: list[int] = []
    for s in range(timeline.setup_slices):  # the start-up's draws, as the AVR's run made them
        y = backend.sense(0)
        if s % 2 == 0:
            registers = rig.words(y)
    from upright.config.tables import ImuTable
    from upright.sense.sensors import ACCEL_RANGES, GYRO_RANGES

    tables = config.tables
    part = tables.sensors.imu if tables is not None and tables.sensors else ImuTable()
    accel_scale = ACCEL_G / ACCEL_RANGES[part.accel_range][1]  # the sketch's, in double
    gyro_scale = (math.pi / 180.0) / GYRO_RANGES[part.gyro_range][1]
    raw = [struct.unpack(">7h", d) for d in timeline.bias_raw]
    bias = [sum(r[4 + i] * gyro_scale for r in raw) / max(len(raw), 1) for i in range(3)]
    axes = rig.axes
    decoded = rig.per_turn * wiring.decoding / 4
    reads = dict(timeline.reads)  # slice → the words the AVR read in it (one a tick)
    by_input = {s: j for j, s in enumerate(timeline.inputs)}
    applies = {s + 1: j for j, s in enumerate(timeline.outputs)}
    pending: dict[int, float] = {}
    words: tuple[int, ...] | None = tuple(registers) if -1 in reads else None
    zero = rig.count()
    duty = 0.0
    thetas, duties = [], []

    def step(k: int) -> None:
        """The tick whose inputs the AVR took in slice k, if one did."""
        if k not in by_input or words is None:
            return
        count = rig.count()
        if wiring.decoding == 2:  # A's edges: each wheel's, the right one mirrored
            left = math.floor((count + 1) / 2) - math.floor((zero + 1) / 2)
            right = -(math.floor((1 - count) / 2) - math.floor((1 - zero) / 2))
            edges = 0.5 * (left + right)
        else:
            edges = count - zero
        accel = [w * accel_scale for w in words[:3]]
        gyro = [words[4 + i] * gyro_scale - bias[i] for i in range(3)]
        a_fwd, s_fwd = axes["forward_axis"]
        a_up, s_up = axes["up_axis"]
        a_pitch, s_pitch = axes["pitch_axis"]
        values = [s_fwd * accel[a_fwd], s_up * accel[a_up], s_pitch * gyro[a_pitch],
                  edges * 2 * math.pi / decoded]
        volts = backend.battery_terminal() if wiring.battery_divider > 0 else 0.0
        timeline.twin_seen.append(values)
        out, _ = host.step(values, float(volts or 0.0))
        timeline.twin_steps.append(out)
        level = int(min(abs(out), 1.0) * 255.0 + 0.5)
        pending[by_input[k]] = math.copysign(level / 255.0, out) if level else 0.0

    step(-1)  # a first tick whose inputs the AVR took in the start-up's last slice
    for k in range(slices):
        y = backend.sense(k)
        if k % 2 == 0:
            registers = rig.words(y)
        if k in reads:
            words = tuple(registers)
        step(k)
        if k in applies and applies[k] in pending:
            duty = pending.pop(applies[k])
        backend.actuate(k, np.array([[duty]]))
        thetas.append(float(backend.state[2]))
        duties.append(duty)
    return np.asarray(thetas), np.asarray(duties)
