"""The config tables of the runtime and the robot's wiring: ``[runtime]`` and ``[hardware]``.

- ``[runtime]``: ``rate`` (Hz; default the scenario's, and it must be the rate the design and
  filters were made for), ``max_late`` (periods a tick may start late before the watchdog stops
  the motors), ``sensor_timeout`` (s without an IMU reading before it does), ``block_rows``
  (telemetry rows per crash-safe block), ``spin`` (s of busy-waiting before each deadline),
  ``window`` (s of per-tick arrays kept in memory; the log keeps every tick),
  ``on_log_failure`` ("stop": motors off when the log cannot be written; "continue").
- ``[hardware]`` (``upright run`` without ``--sim``): the MPU-6050's ``i2c_bus``,
  ``imu_address`` and mounting (``forward_axis``, ``up_axis``, ``pitch_axis``: "+x", "-z", ...;
  the pitch axis's positive rotation must lean the body towards −x), ``calibration_samples``;
  the quadrature encoders' GPIO pins ``left_encoder`` and ``right_encoder`` ([A, B]; decoded
  on every edge) and ``wheel_counts_per_rev`` (counts a wheel turn on every edge; default
  ``[sensors.encoder]``'s counts_per_rev × gear_ratio, its one source); the H-bridge's pins
  ``left_motor`` and ``right_motor`` ([forward, backward, pwm]) and ``pwm_frequency`` (Hz);
  ``battery_monitor`` ("fixed", reading ``battery_voltage`` V, or "ina219" at ``battery_address``).
"""

from __future__ import annotations

from typing import Literal

from upright._checks import nonnegative, positive
from upright.config.base import Table
from upright.errors import ParameterError

__all__ = ["ArduinoTable", "HardwareTable", "RuntimeTable", "check_hardware", "check_runtime"]


class RuntimeTable(Table):
    """``[runtime]``."""

    rate: float | None = None
    max_late: float = 2.0
    sensor_timeout: float = 0.02
    block_rows: int = 50
    spin: float = 0.001
    window: float = 60.0
    on_log_failure: Literal["stop", "continue"] = "stop"


class HardwareTable(Table):
    """``[hardware]`` (defaults: a Raspberry Pi with an MPU-6050 on I²C bus 1)."""

    i2c_bus: int = 1
    imu_address: int = 0x68
    forward_axis: str = "+x"
    up_axis: str = "+z"
    pitch_axis: str = "+y"
    calibration_samples: int = 200
    left_encoder: list[int] = [17, 27]
    right_encoder: list[int] = [22, 23]
    wheel_counts_per_rev: float | None = None
    left_motor: list[int] = [5, 6, 12]
    right_motor: list[int] = [20, 21, 13]
    pwm_frequency: float = 20000.0
    battery_monitor: Literal["fixed", "ina219"] = "fixed"
    battery_voltage: float = 11.1
    battery_address: int = 0x40


class ArduinoTable(Table):
    """``[arduino]``: the exported sketch's board and wiring (``export --target arduino``,
    ``pil``); pins left out are the board's defaults (:mod:`upright.export.boards`)."""

    board: Literal["uno", "nano", "mega"] = "uno"
    left_encoder: list[int] | None = None
    right_encoder: list[int] | None = None
    left_motor: list[int] | None = None
    right_motor: list[int] | None = None
    battery_pin: int = 0
    battery_divider: float = 0.0


AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


MAX_LATE = 1e6
"""periods: a watchdog that lets a tick start later than this (an hour and more) is none."""
MAX_SENSOR_TIMEOUT = 1.0
"""s: a balancing robot falls well within a second without its IMU."""
GPIO_PINS = range(0, 28)
"""The Raspberry Pi header's BCM GPIO numbers."""
I2C1_PINS = (2, 3)
"""SDA and SCL of I²C bus 1, taken when the IMU is on it."""


def check_runtime(table: RuntimeTable, scenario_rate: float | None = None) -> None:
    """The ``[runtime]`` values; errors name the key. With the scenario's rate (what the
    design and the filters were made for): ``rate`` must be it and ``spin`` under a period."""
    if table.rate is not None:
        positive("rate", table.rate, "Hz")
        if scenario_rate is not None and abs(table.rate - scenario_rate) > 1e-9 * scenario_rate:
            raise ParameterError("rate", table.rate, f"the rate the design and the filters were "
                                 f"made for (scenario.rate = {scenario_rate:g} Hz); run at that "
                                 "rate or design at this one")
    if not 0 < table.max_late <= MAX_LATE:
        raise ParameterError("max_late", table.max_late, f"periods in (0, {MAX_LATE:g}]")
    if not 0 < table.sensor_timeout <= MAX_SENSOR_TIMEOUT:
        raise ParameterError("sensor_timeout", table.sensor_timeout,
                             f"seconds in (0, {MAX_SENSOR_TIMEOUT:g}] (the robot falls in less "
                             "without its IMU)")
    if not 1 <= table.block_rows <= 100_000:
        raise ParameterError("block_rows", table.block_rows, "an integer from 1 to 100000")
    nonnegative("spin", table.spin, "s")
    rate = table.rate or scenario_rate
    if rate is not None and table.spin >= 1.0 / rate:
        raise ParameterError("spin", table.spin, f"seconds less than one period "
                             f"({1.0 / rate:g} s at {rate:g} Hz)")
    positive("window", table.window, "s")


def check_hardware(table: HardwareTable) -> None:
    """The ``[hardware]`` values; errors name the key."""
    axes = {}
    for key in ("forward_axis", "up_axis", "pitch_axis"):
        value = getattr(table, key)
        if value not in AXES:
            raise ParameterError(key, value, f"one of {', '.join(AXES)}")
        axes[key] = value[1]
    if len(set(axes.values())) != 3:
        raise ParameterError("pitch_axis", table.pitch_axis, "three different axes for "
                             "forward, up and pitch")
    if not 0 <= table.i2c_bus <= 32:
        raise ParameterError("i2c_bus", table.i2c_bus, "an I²C bus number 0–32 (/dev/i2c-N)")
    taken: dict[int, str] = ({pin: "I²C bus 1 (SDA, SCL)" for pin in I2C1_PINS}
                             if table.i2c_bus == 1 else {})
    for key, count in (("left_encoder", 2), ("right_encoder", 2), ("left_motor", 3),
                       ("right_motor", 3)):
        pins = getattr(table, key)
        if len(pins) != count or any(p not in GPIO_PINS for p in pins):
            raise ParameterError(key, pins, f"{count} GPIO numbers 0–27")
        for pin in pins:
            if pin in taken:
                raise ParameterError(key, pins, f"GPIO pins nothing else uses (GPIO {pin} is "
                                     f"taken by {taken[pin]})")
            taken[pin] = key
    for key in ("imu_address", "battery_address"):
        if not 0x08 <= getattr(table, key) <= 0x77:
            raise ParameterError(key, getattr(table, key), "a 7-bit I²C address 0x08–0x77")
    if table.battery_monitor == "ina219" and table.battery_address == table.imu_address:
        raise ParameterError("battery_address", table.battery_address,
                             "an address other than the IMU's (imu_address)")
    if not 1 <= table.calibration_samples <= 100_000:
        raise ParameterError("calibration_samples", table.calibration_samples,
                             "an integer from 1 to 100000")
    for key, unit, top in (("wheel_counts_per_rev", "counts", 1e7),
                           ("pwm_frequency", "Hz", 1e6), ("battery_voltage", "V", 100.0)):
        if getattr(table, key) is None:
            continue
        value = positive(key, getattr(table, key), unit)
        if value > top:
            raise ParameterError(key, value, f"at most {top:g} {unit}")
