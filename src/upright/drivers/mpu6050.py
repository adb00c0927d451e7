"""The InvenSense MPU-6050 over I²C, register by register (MPU-6000/6050 Register Map rev 4.2).

Start-up: check WHO_AM_I (0x75 reads 0x68), reset the part (PWR_MGMT_1 bit 7), wake it with
the X-gyro PLL as clock (PWR_MGMT_1 = 0x01), set the digital low-pass filter (CONFIG),
the sample divider (SMPLRT_DIV), the gyro and accelerometer ranges (GYRO_CONFIG, ACCEL_CONFIG,
bits 4:3), then average ``calibration_samples`` gyro readings with the robot held still: their
mean is the gyro bias, subtracted from then on (too much spread: the robot moved, and start-up
stops). Each read is one 14-byte burst from ACCEL_XOUT_H (0x3B): accelerometer X, Y, Z,
temperature, gyro X, Y, Z, big-endian two's complement.

The body's axes come from the mounting: ``forward``, ``up`` and ``pitch`` name the IMU axes
("+x" … "-z") along the body's forward and up directions, and the axis about which a lean
towards −x (θ > 0, the seed's sign) is a positive rotation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from upright.errors import ParameterError, UprightError
from upright.runtime.hal import SensorTimeoutError
from upright.sense.sensors import ACCEL_RANGES, DLPF_HZ, G0, GYRO_RANGES  # the part's

__all__ = ["MPU6050Driver", "open_bus"]

WHO_AM_I, PWR_MGMT_1, SMPLRT_DIV, CONFIG = 0x75, 0x6B, 0x19, 0x1A
GYRO_CONFIG, ACCEL_CONFIG, ACCEL_XOUT_H = 0x1B, 0x1C, 0x3B
DEVICE_ID = 0x68
STANDARD_GRAVITY = G0
AXIS = {"x": 0, "y": 1, "z": 2}


class I2CBus(Protocol):
    """The part of ``smbus2.SMBus`` the driver uses."""

    def read_byte_data(self, address: int, register: int) -> int: ...
    def write_byte_data(self, address: int, register: int, value: int) -> None: ...
    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]: ...


def open_bus(number: int) -> Any:
    """``smbus2.SMBus(number)`` (the ``hardware`` extra)."""
    from upright.drivers._extras import require

    return require("smbus2", "MPU-6050").SMBus(number)


class MPU6050Driver:
    """An MPU-6050 on ``bus`` at ``address``: (a_fwd, a_up, θ̇) in m/s², m/s², rad/s."""

    def __init__(self, bus: I2CBus, address: int = 0x68, *, forward: str = "+x",
                 up: str = "+z", pitch: str = "+y", bandwidth: int = 94, gyro_range: int = 250,
                 accel_range: int = 2, sample_divider: int = 0,
                 calibration_samples: int = 200, calibration_period: float = 0.005,
                 max_calibration_spread: float = math.radians(2.0),
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.bus, self.address = bus, address
        self._axes = [_axis(name, value) for name, value in
                      (("forward", forward), ("up", up), ("pitch", pitch))]
        if len({axis for axis, _ in self._axes}) != 3:
            raise ParameterError("pitch", pitch, "three different axes for forward, up, pitch")
        if bandwidth not in DLPF_HZ:
            raise ParameterError("bandwidth", bandwidth, f"one of {sorted(DLPF_HZ)} Hz")
        if gyro_range not in GYRO_RANGES:
            raise ParameterError("gyro_range", gyro_range, f"one of {sorted(GYRO_RANGES)} °/s")
        if accel_range not in ACCEL_RANGES:
            raise ParameterError("accel_range", accel_range, f"one of {sorted(ACCEL_RANGES)} g")
        self.bandwidth, self.gyro_range, self.accel_range = bandwidth, gyro_range, accel_range
        self.sample_divider = sample_divider
        self.calibration_samples = calibration_samples
        self.calibration_period = calibration_period
        self.max_calibration_spread = max_calibration_spread
        self.sleep = sleep
        self.gyro_bias = np.zeros(3)
        self._gyro_scale = math.radians(1.0) / GYRO_RANGES[gyro_range][1]  # rad/s per LSB
        self._accel_scale = STANDARD_GRAVITY / ACCEL_RANGES[accel_range][1]  # m/s² per LSB

    def start(self) -> None:
        """Identify, reset, wake and configure the part, then calibrate the gyro."""
        try:
            who = self.bus.read_byte_data(self.address, WHO_AM_I)
        except OSError as error:
            raise SensorTimeoutError(f"MPU-6050 at 0x{self.address:02x}: no answer on the I²C "
                                     f"bus ({error}); check the wiring and the address") from None
        if who & 0x7E != DEVICE_ID & 0x7E:
            raise UprightError(f"MPU-6050 at 0x{self.address:02x}: WHO_AM_I reads 0x{who:02x}, "
                               f"expected 0x{DEVICE_ID:02x}: not an MPU-6050")
        write = self.bus.write_byte_data
        write(self.address, PWR_MGMT_1, 0x80)  # device reset
        self.sleep(0.1)
        write(self.address, PWR_MGMT_1, 0x01)  # awake, clock: PLL with the X gyro
        self.sleep(0.01)
        write(self.address, CONFIG, DLPF_HZ[self.bandwidth])
        write(self.address, SMPLRT_DIV, self.sample_divider)
        write(self.address, GYRO_CONFIG, GYRO_RANGES[self.gyro_range][0] << 3)
        write(self.address, ACCEL_CONFIG, ACCEL_RANGES[self.accel_range][0] << 3)
        self.calibrate()

    def calibrate(self) -> None:
        """The gyro's bias: the mean of still readings (refused if the robot moved)."""
        self.gyro_bias = np.zeros(3)
        samples = []
        for _ in range(self.calibration_samples):
            samples.append(self.raw()[1])
            self.sleep(self.calibration_period)
        rates = np.array(samples)
        spread = float(np.max(rates.max(axis=0) - rates.min(axis=0)))
        if spread > self.max_calibration_spread:
            raise UprightError(f"MPU-6050 gyro calibration: the readings spread over "
                               f"{math.degrees(spread):.1f} °/s (at most "
                               f"{math.degrees(self.max_calibration_spread):.1f}): the robot "
                               "moved; hold it still at start-up")
        self.gyro_bias = rates.mean(axis=0)

    def raw(self) -> tuple[np.ndarray, np.ndarray]:
        """The accelerometer (m/s²) and gyro (rad/s, bias removed) on the IMU's own axes."""
        try:
            block = self.bus.read_i2c_block_data(self.address, ACCEL_XOUT_H, 14)
        except OSError as error:
            raise SensorTimeoutError(f"MPU-6050 read failed: {error}") from None
        words = [_signed(block[i], block[i + 1]) for i in range(0, 14, 2)]
        accel = np.array(words[0:3], dtype=np.float64) * self._accel_scale
        gyro = np.array(words[4:7], dtype=np.float64) * self._gyro_scale - self.gyro_bias
        return accel, gyro

    def read(self) -> tuple[float, float, float]:
        """(a_fwd, a_up, θ̇) on the body's axes."""
        accel, gyro = self.raw()
        (fwd, s_fwd), (up, s_up), (pitch, s_pitch) = self._axes
        return s_fwd * float(accel[fwd]), s_up * float(accel[up]), s_pitch * float(gyro[pitch])

    def read_turning(self) -> tuple[float, float, float, float]:
        """(a_fwd, a_up, θ̇, ω_up): and the rate about the body's up axis (the right-hand
        rule about +up: counter-clockwise seen from above), from the same burst."""
        accel, gyro = self.raw()
        (fwd, s_fwd), (up, s_up), (pitch, s_pitch) = self._axes
        return (s_fwd * float(accel[fwd]), s_up * float(accel[up]),
                s_pitch * float(gyro[pitch]), s_up * float(gyro[up]))


def _axis(name: str, value: str) -> tuple[int, float]:
    if len(value) != 2 or value[0] not in "+-" or value[1] not in AXIS:
        raise ParameterError(name, value, 'an axis "+x", "-x", "+y", "-y", "+z" or "-z"')
    return AXIS[value[1]], 1.0 if value[0] == "+" else -1.0


def _signed(high: int, low: int) -> int:
    value = (high << 8) | low
    return value - 0x10000 if value & 0x8000 else value
