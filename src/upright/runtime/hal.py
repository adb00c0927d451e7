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
from upright.errors import ParameterError, UprightError
from upright.interfaces import SEED_STATE_NAMES, Backend, Bounds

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

    def read_turning(self) -> tuple[float, float, float, float]:
        """(a_fwd, a_up, θ̇, ω_up): :meth:`read`'s, and the rate about the body's up axis
        (rad/s, counter-clockwise seen from above: the robot that turns' yaw gyro)."""
        ...


class EncoderDevice(Protocol):
    """A wheel's quadrature encoder."""

    def angle(self) -> float:
        """The wheel's angle relative to the body since start-up (rad), +x forward."""
        ...


class MotorDriver(Protocol):
    """An H-bridge driving the wheel motors: one duty for all, or one a wheel."""

    def write(self, duty: float) -> None:
        """Drive with ``duty`` in [−1, 1] (+: the robot rolls towards +x)."""
        ...

    def write_each(self, duties: Sequence[float]) -> None:
        """Drive each wheel's motor at its duty, [left, right] (+: that wheel forwards)."""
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
    """A real robot: an IMU, wheel encoders (averaged), a motor driver, a battery monitor.

    With ``turning`` it is the robot that turns: the yaw gyro too, each encoder its own
    channel (:data:`~upright.sense.turning.TURNING_CHANNELS`, left then right) and a duty a
    wheel."""

    def __init__(self, imu: ImuDevice, encoders: Sequence[EncoderDevice], motors: MotorDriver,
                 battery: BatteryMonitor | None = None, *, turning: bool = False) -> None:
        self.imu, self.encoders, self.motors, self.battery = imu, list(encoders), motors, battery
        self.turning = bool(turning)
        if self.turning:
            from upright.sense.turning import TURNING_CHANNELS

            if len(self.encoders) != 2:
                raise ParameterError("encoders", len(self.encoders),
                                     "two, left and right, for the robot that turns")
            from upright.plants.diffdrive import DiffDriveRobot

            self.channels: tuple[str, ...] = TURNING_CHANNELS
            self.names: tuple[str, ...] = DiffDriveRobot.state_names  # the runtime's loop size
            self.reference_names: tuple[str, ...] = DiffDriveRobot.reference_names
        else:
            self.channels = ("accel_fwd", "accel_up", "gyro") + (("encoder",) if encoders
                                                                 else ())
            self.names = SEED_STATE_NAMES
            self.reference_names = SEED_STATE_NAMES
        self.m = 2 if self.turning else 1
        self._stopped = False

    def start(self) -> None:
        """Motors off, then the IMU configured and calibrated; commands are taken again."""
        self.motors.stop()
        self.imu.start()
        self._stopped = False

    def sense(self, k: int) -> FloatArray:
        """The IMU (nan if it did not answer) and the encoders' mean angle."""
        y = np.full(len(self.channels), math.nan)
        if self.turning:
            with contextlib.suppress(SensorTimeoutError):
                y[:4] = self.imu.read_turning()
            y[4], y[5] = self.encoders[0].angle(), self.encoders[1].angle()
            return y
        with contextlib.suppress(SensorTimeoutError):
            y[:3] = self.imu.read()
        if self.encoders:
            y[3] = sum(e.angle() for e in self.encoders) / len(self.encoders)
        return y

    def bounds(self) -> Bounds:
        """A duty in [−1, 1] (a wheel, for the robot that turns)."""
        m = 2 if self.turning else 1
        return Bounds(lower=np.full(m, -1.0), upper=np.full(m, 1.0))

    def battery_voltage(self) -> float | None:
        """The monitor's reading, if there is one."""
        return None if self.battery is None else self.battery.voltage()

    def actuate(self, k: int, command: FloatArray) -> FloatArray:
        """Write the duty (clipped to [−1, 1]); nothing once stopped."""
        if self.turning:
            if self._stopped:
                return np.zeros((1, 2))
            duties = np.clip(np.asarray(command, dtype=np.float64).reshape(2), -1.0, 1.0)
            self.motors.write_each([float(duties[0]), float(duties[1])])
            return duties[np.newaxis]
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
