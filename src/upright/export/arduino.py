"""An Arduino sketch around the exported loop: an MPU-6050 on Wire (the same register setup
and start-up gyro calibration as :mod:`upright.drivers.mpu6050`), quadrature encoders on
interrupts, a TB6612FNG/L298N-style dual H-bridge (two direction pins and a PWM pin per
motor), a battery divider on an analog pin, and the loop paced on absolute deadlines with a
watchdog that stops the motors on an overrun. It prints its telemetry on the serial port at
115200 baud: a header line, then every few ticks a CSV row (:func:`telemetry_columns`; the
documented CSV of :mod:`upright.identify.logs`, with NMEA's ``*HH`` check at the end of each
row, which ``upright record`` verifies and strips), formatted by ``upright_telemetry.c``
(:data:`TELEMETRY_C`, compiled and tested on the host), skipped when the port's buffer has no
room for it.

For the robot that turns, the sketch also reads the yaw gyro and each encoder, drives each
wheel at its own duty, and takes its commands from the serial port: a line ``speed yaw_rate``
(m/s, rad/s; spaces or a comma between), parsed by ``upright_command.c``
(:data:`COMMAND_C`, compiled and tested on the host); with no valid line for
``COMMAND_TIMEOUT`` seconds the command is (0, 0): it stops where it is, balancing.

The sketch and its parsers are C checked in beside this module (``csrc/``: the same in every
export, read, compiled and diffed as C); what differs from robot to robot is the generated
parameter header ``upright_board.h`` (:func:`board_header`), which the sketch reads."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from upright._version import __version__
from upright.config.boards import Wiring, arduino_wiring
from upright.config.runtime import HardwareTable
from upright.config.tables import POLOLU_WHEEL_COUNTS, ImuTable
from upright.errors import ConfigError
from upright.sense.sensors import ACCEL_RANGES, DLPF_HZ, GYRO_RANGES, nearest_dlpf

__all__ = ["BAUD", "BAUDS", "COMMAND_C", "COMMAND_H", "COMMAND_TIMEOUT", "EXPERIMENT_C",
           "EXPERIMENT_H", "TELEMETRY_C", "TELEMETRY_H", "TELEMETRY_RATE", "arduino_sketch",
           "telemetry_columns", "telemetry_row"]


def _axis(value: str) -> tuple[int, str]:
    return "xyz".index(value[1]), "1.0f" if value[0] == "+" else "-1.0f"


COMMAND_TIMEOUT = 0.5
"""s without a valid command line before the turning robot's sketch stops it."""
BAUD = 115200

CSRC = Path(__file__).with_name("csrc")
"""The sketch's C that is the same in every export: read, linted and diffed as C there."""


def _source(name: str) -> str:
    return (CSRC / name).read_text()


COMMAND_H, COMMAND_C = _source("upright_command.h"), _source("upright_command.c")
"""A serial command line, ``speed yaw_rate``, parsed (the turning robot's sketch)."""
EXPERIMENT_H, EXPERIMENT_C = _source("upright_experiment.h"), _source("upright_experiment.c")
"""The experiments' lines, ``duty D`` and ``balance V A``, parsed."""
TELEMETRY_H, TELEMETRY_C = _source("upright_telemetry.h"), _source("upright_telemetry.c")
"""A telemetry line formatted, a field at a time."""
SKETCH = _source("upright_robot.ino")
"""``upright_robot.ino``: the same in every export; :func:`board_header` its parameters."""


TELEMETRY_RATE = 50.0
"""Hz: how often the sketch prints a telemetry line by default (a line is about 80 bytes; at
115200 baud the port carries about 140 a second)."""

def telemetry_row(text: str, count: int) -> list[float] | None:
    """The row's numbers, or None when its check (``*HH``: the XOR of the bytes before the
    ``*``) is missing or wrong, or a cell is not a number."""
    body, star, check = text.rpartition("*")
    if not star or len(check) != 2:
        return None
    xor = 0
    for byte in body.encode("ascii", errors="replace"):
        xor ^= byte
    if f"{xor:02X}" != check:
        return None
    cells = body.split(",")
    if len(cells) != count:
        return None
    try:
        return [float(cell) for cell in cells]
    except ValueError:
        return None


def telemetry_columns(record: dict[str, Any]) -> list[str]:
    """The header of the sketch's telemetry: t, the loop's channels, the duties, battery."""
    turning = record["robot"] == "DiffDriveRobot"
    duties = ["duty_left", "duty_right"] if turning else ["duty"]
    return ["t", *record["channels"], *duties, "battery"]


BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 250000, 460800, 500000, 1000000, 2000000)
"""The serial port's rates the sketch may be exported with (an ATmega at 16 MHz runs 250000,
500000, 1000000 and 2000000 exactly)."""


def arduino_sketch(record: dict[str, Any], hardware: HardwareTable | None, *,
                   telemetry_rate: float = TELEMETRY_RATE, baud: int = BAUD,
                   imu: ImuTable | None = None, wiring: Wiring | None = None,
                   counts: float = POLOLU_WHEEL_COUNTS, sensor_timeout: float = 0.02
                   ) -> dict[str, str]:
    """The sketch's own files: ``upright_robot.ino`` (:data:`SKETCH`, the same in every
    export) and ``upright_board.h``, its parameters (:func:`board_header`)."""
    return {"upright_robot.ino": SKETCH,
            "upright_board.h": board_header(record, hardware, telemetry_rate=telemetry_rate,
                                            baud=baud, imu=imu, wiring=wiring, counts=counts,
                                            sensor_timeout=sensor_timeout)}


def board_header(record: dict[str, Any], hardware: HardwareTable | None, *,
                 telemetry_rate: float = TELEMETRY_RATE, baud: int = BAUD,
                 imu: ImuTable | None = None, wiring: Wiring | None = None,
                 counts: float = POLOLU_WHEEL_COUNTS, sensor_timeout: float = 0.02) -> str:
    """The text of ``upright_board.h``, the sketch's parameters: the MPU-6050 set up as
    ``[sensors.imu]`` says (its ranges, the nearest DLPF bandwidth), the part the design
    simulated; its pins as ``wiring`` says (default: the Uno's); ``counts`` a wheel turn on
    every edge of both channels, scaled to the edges the sketch decodes. ``[hardware]`` gives
    the IMU's address, mounting and calibration (its GPIO pins are the Pi's, not the
    board's). With no IMU reading for ``sensor_timeout`` s (``[runtime]``: the part gone from
    the bus, a bus that hangs, which Wire's timeout ends) the motors stop, as the runtime's
    watchdog does."""
    hw = hardware or HardwareTable()
    pins = wiring or arduino_wiring(None)
    part = imu or ImuTable()
    turning = record["robot"] == "DiffDriveRobot"
    if not (math.isfinite(telemetry_rate) and 0.0 <= telemetry_rate <= record["rate"]):
        raise ConfigError(f"--telemetry-rate {telemetry_rate:g}: expected Hz in [0, the loop's "
                          f"rate {record['rate']:g}] (0: no telemetry)")
    if baud not in BAUDS:
        raise ConfigError(f"--baud {baud}: expected one of {', '.join(map(str, BAUDS))}")
    every = 0 if telemetry_rate == 0 else max(round(record["rate"] / telemetry_rate), 1)
    duties = 2 if turning else 1
    parts = len(record["channels"]) + duties + 3  # the time, the values, battery, the check
    fields = -(-parts // max(every - 1, 1)) if every else parts
    period_us = round(1e6 / record["rate"])
    return "\n".join([
        f"/* upright_board.h — generated by upright {__version__}; do not edit.",
        f" * {_what(record, turning, period_us)}{_notes(turning, baud)} */",
        "#ifndef UPRIGHT_BOARD_H", "#define UPRIGHT_BOARD_H", "",
        f"#define UP_TURNING {int(turning)}  /* the robot that turns: two duties, commands */",
        f"#define UP_ENCODER {int(len(record['channels']) == 4)}  /* the loop reads the "
        "wheels' mean angle */",
        f"#define UP_DUTIES {duties}", f"#define UP_NX_HAT {6 if turning else 4}",
        f"#define UP_BAUD {baud}UL",
        f"#define UP_PERIOD_US {period_us}UL  /* {record['rate']:g} Hz */",
        f"#define UP_SENSOR_TIMEOUT_US {round(sensor_timeout * 1e6)}UL  /* no IMU: stop */",
        f"#define UP_COMMAND_TIMEOUT_US {round(COMMAND_TIMEOUT * 1e6)}UL  /* no command: "
        "stop */", "",
        *_imu_lines(hw, part), "", *_pin_lines(pins, counts), "",
        f"#define UP_TELEMETRY_EVERY {every}U  /* ticks between lines; 0: none */",
        f"#define UP_TELEMETRY_FIELDS {fields}  /* formatted a tick */",
        f'#define UP_TELEMETRY_HEADER "{",".join(telemetry_columns(record))}"', "",
        "#endif", ""])


def _what(record: dict[str, Any], turning: bool, period_us: int) -> str:
    what = "The loop of the robot that turns" if turning else "The balancing loop"
    return (f"{what} at {record['rate']:g} Hz ({period_us} us): MPU-6050 -> estimator ->\n"
            f" * controller -> {'PWM mapper -> ' if record['pwm'] else ''}H-bridge, from "
            "upright_loop.c; upright_robot.ino runs it.")


def _notes(turning: bool, baud: int) -> str:
    notes = (f'\n * Commands: lines "speed yaw_rate" (m/s, rad/s) at {baud} baud on the serial'
             f"\n * port; none for {COMMAND_TIMEOUT:g} s: it stops, balancing." if turning else "")
    return notes + ('\n * Identification: a line "duty D" opens the loop and drives the motors '
                    "at D\n * (upright record --experiment wheels sends them); none for "
                    f"{COMMAND_TIMEOUT:g} s:\n * duty 0." + ("" if turning else
                    '\n * "balance V A" drives it at V m/s with a +-A duty excitation (record'
                    "\n * --experiment balance); none for 0.5 s: it stops where it is.") +
                    "\n * Telemetry: a CSV row every few ticks (upright record reads them).")


def _imu_lines(hw: HardwareTable, part: ImuTable) -> list[str]:
    fs_sel, gyro_lsb = GYRO_RANGES[part.gyro_range]
    afs_sel, accel_lsb = ACCEL_RANGES[part.accel_range]
    dlpf_hz = nearest_dlpf(part.bandwidth)
    (fwd, s_fwd), (up, s_up), (pitch, s_pitch) = (_axis(hw.forward_axis), _axis(hw.up_axis),
                                                  _axis(hw.pitch_axis))
    return [f"#define UP_IMU_ADDRESS 0x{hw.imu_address:02X}",
            f"/* [hardware] mounting: forward {hw.forward_axis}, up {hw.up_axis}, pitch "
            f"{hw.pitch_axis} */",
            f"#define UP_FWD_AXIS {fwd}", f"#define UP_FWD_SIGN {s_fwd}",
            f"#define UP_UP_AXIS {up}", f"#define UP_UP_SIGN {s_up}",
            f"#define UP_PITCH_AXIS {pitch}", f"#define UP_PITCH_SIGN {s_pitch}",
            f"/* +-{part.accel_range} g and +-{part.gyro_range} deg/s, the DLPF at {dlpf_hz} Hz "
            "([sensors.imu]) */",
            f"#define UP_AFS_SEL {afs_sel}", f"#define UP_ACCEL_LSB {accel_lsb:.1f}f",
            f"#define UP_FS_SEL {fs_sel}", f"#define UP_GYRO_LSB {gyro_lsb:.1f}f",
            f"#define UP_DLPF_CFG {DLPF_HZ[dlpf_hz]}  /* CONFIG: DLPF {dlpf_hz} Hz */",
            f"#define UP_CALIBRATION_SAMPLES {hw.calibration_samples}"]


def _pin_lines(pins: Wiring, counts: float) -> list[str]:
    decoded = counts * pins.decoding / 4
    edges = ("every edge of both channels" if pins.decoding == 4
             else "channel A's rising and falling")
    if pins.battery_divider > 0:
        battery_scale = f"{pins.board.adc_reference * pins.battery_divider / 1023.0!r}f"
        battery_words = (f"a divider of {pins.battery_divider:g}:1 on A{pins.battery_pin}, "
                         f"the ADC's {pins.board.adc_reference:g} V over 1023 counts")
    else:
        battery_scale = "0.0f"
        battery_words = ("not measured ([arduino] battery_divider = 0): the loop believes "
                         "its design voltage throughout")
    return [f"/* {pins.board.title} ({pins.board.mcu}, {pins.board.f_cpu // 1_000_000} MHz): "
            "encoders [A, B], motors [forward, backward, pwm] */",
            f"#define UP_ENC_L_A {pins.left_encoder[0]}",
            f"#define UP_ENC_L_B {pins.left_encoder[1]}",
            f"#define UP_ENC_R_A {pins.right_encoder[0]}",
            f"#define UP_ENC_R_B {pins.right_encoder[1]}",
            f"#define UP_MOTOR_L {', '.join(map(str, pins.left_motor))}",
            f"#define UP_MOTOR_R {', '.join(map(str, pins.right_motor))}",
            f"/* {pins.decoding} edges a quadrature cycle counted ({edges}): {decoded:g} counts "
            f"a wheel turn ({counts:g} on every edge x {pins.decoding}/4) */",
            f"#define UP_DECODING {pins.decoding}",
            f"#define UP_RAD_PER_COUNT {2 * math.pi / decoded!r}f",
            f"#define UP_BATTERY_PIN A{pins.battery_pin}",
            f"/* the battery: {battery_words} */",
            f"#define UP_BATTERY_VOLTS_PER_COUNT {battery_scale}"]
