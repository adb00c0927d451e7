"""Drivers for the common hobby parts: an MPU-6050 on I²C, quadrature encoders and a dual
H-bridge on GPIO, an INA219 battery monitor. Each needs the ``hardware`` extra
(``pip install 'upright[hardware]'``: smbus2, gpiozero), imported only when it is used."""

from __future__ import annotations

from typing import TYPE_CHECKING

from upright.config.runtime import HardwareTable
from upright.runtime.hal import HardwareBackend

if TYPE_CHECKING:
    from upright.config.tables import ImuTable

__all__ = ["build_backend"]


def build_backend(table: HardwareTable, *, turning: bool = False,
                  imu: ImuTable | None = None, counts: float | None = None) -> HardwareBackend:
    """The robot as ``[hardware]`` wires it (``turning``: a duty a wheel, each encoder and the
    yaw gyro read); the MPU-6050 at ``[sensors.imu]``'s ranges and the DLPF bandwidth nearest
    its ``bandwidth``: the part the design simulated; ``counts`` a wheel turn on every edge
    (default ``wheel_counts_per_rev``, else Pololu's 48 × 46.85)."""
    from upright.config.tables import ImuTable
    from upright.drivers.battery import INA219, FixedBattery
    from upright.drivers.gpio import HBridge, QuadratureEncoder
    from upright.drivers.mpu6050 import MPU6050Driver, open_bus
    from upright.sense.sensors import nearest_dlpf

    part = imu or ImuTable()
    bus = open_bus(table.i2c_bus)
    imu_driver = MPU6050Driver(bus, table.imu_address, forward=table.forward_axis,
                               up=table.up_axis, pitch=table.pitch_axis,
                               calibration_samples=table.calibration_samples,
                               gyro_range=part.gyro_range, accel_range=part.accel_range,
                               bandwidth=nearest_dlpf(part.bandwidth))
    from upright.config.tables import POLOLU_WHEEL_COUNTS

    per_turn = counts or table.wheel_counts_per_rev or POLOLU_WHEEL_COUNTS
    encoders = [QuadratureEncoder(table.left_encoder, per_turn),
                QuadratureEncoder(table.right_encoder, per_turn, sign=-1.0)]
    motors = HBridge([table.left_motor, table.right_motor], table.pwm_frequency)
    battery = (FixedBattery(table.battery_voltage) if table.battery_monitor == "fixed"
               else INA219(bus, table.battery_address))
    return HardwareBackend(imu_driver, encoders, motors, battery, turning=turning)
