"""The hardware abstraction: what the runtime needs from a robot, and the parts it is made of.

A :class:`Backend` gives the runtime the measurement vector in the estimator's channel order
(``accel_fwd, accel_up, gyro[, encoder]``; m/s², rad/s, rad), takes the command (PWM duty, or
force for the seed's robot), stops the motors, and reads the battery. :class:`HardwareBackend`
builds one from the devices (an IMU, wheel encoders, a motor driver, a battery monitor);
:class:`~upright.runtime.simulated.SimulatedBackend` is the simulated robot.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from upright._checks import FloatArray
from upright.errors import UprightError
from upright.interfaces import Backend, Bounds

__all__ = ["Backend", "BatteryMonitor", "EncoderDevice", "HardwareBackend", "ImuDevice",
           "MotorDriver", "SensorTimeoutError"]


class SensorTimeoutError(UprightError):
    """A sensor did not answer (an I²C read failed or timed out)."""


class ImuDevice(Protocol):
    """An IMU mounted on the body."""

    def start(self) -> None:
        """Configure the part (and calibrate the gyro, the robot held still)."""
        ...

    def read(self) -> tuple[float, float, float]:
        """(a_fwd, a_up, θ̇): specific force along the body's forward and up axes (m/s²) and
        the tilt rate (rad/s, θ > 0 leaning towards −x). Raises :class:`SensorTimeoutError`."""
        ...


class EncoderDevice(Protocol):
    """A wheel's quadrature encoder."""

    def angle(self) -> float:
        """The wheel's angle relative to the body since start-up (rad), +x forward."""
        ...


class MotorDriver(Protocol):
    """An H-bridge driving the wheel motors with one duty."""

    def write(self, duty: float) -> None:
        """Drive with ``duty`` in [−1, 1] (+: the robot rolls towards +x)."""
        ...

    def stop(self) -> None:
        """Motors off (coast), at once; safe to call from another thread."""
        ...


class BatteryMonitor(Protocol):
    """The battery's voltage."""

    def voltage(self) -> float:
        """Volts."""
        ...


class HardwareBackend:
    """A real robot: an IMU, wheel encoders (averaged), a motor driver, a battery monitor."""

    def __init__(self, imu: ImuDevice, encoders: Sequence[EncoderDevice], motors: MotorDriver,
                 battery: BatteryMonitor | None = None) -> None:
        self.imu, self.encoders, self.motors, self.battery = imu, list(encoders), motors, battery
        self.channels = ("accel_fwd", "accel_up", "gyro") + (("encoder",) if encoders else ())
        self._stopped = False

    def start(self) -> None:
        """Motors off, then the IMU configured and calibrated; commands are taken again."""
        self.motors.stop()
        self.imu.start()
        self._stopped = False

    def sense(self, k: int) -> FloatArray:
        """The IMU (nan if it did not answer) and the encoders' mean angle."""
        y = np.full(len(self.channels), math.nan)
        with contextlib.suppress(SensorTimeoutError):
            y[:3] = self.imu.read()
        if self.encoders:
            y[3] = sum(e.angle() for e in self.encoders) / len(self.encoders)
        return y

    def bounds(self) -> Bounds:
        """A duty in [−1, 1]."""
        return Bounds(lower=np.array([-1.0]), upper=np.array([1.0]))

    def battery_voltage(self) -> float | None:
        """The monitor's reading, if there is one."""
        return None if self.battery is None else self.battery.voltage()

    def actuate(self, k: int, command: FloatArray) -> FloatArray:
        """Write the duty (clipped to [−1, 1]); nothing once stopped."""
        if self._stopped:
            return np.zeros((1, 1))
        duty = min(max(float(command[0, 0]), -1.0), 1.0)
        self.motors.write(duty)
        return np.array([[duty]])

    def stop_motors(self) -> None:
        """Motors off; later commands are ignored."""
        self._stopped = True
        self.motors.stop()

    def health(self) -> str | None:
        """A real robot does not know it fell: the safety layer and the watchdog do."""
        return None
