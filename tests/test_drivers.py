"""The hardware drivers at the register level: an MPU-6050 behind a fake I²C bus that holds the
part's register map (reset values from the MPU-6000/6050 Register Map, rev 4.2: PWR_MGMT_1 =
0x40, asleep; WHO_AM_I = 0x68; everything else 0) and encodes a physical truth into its data
registers the way the part does; gpiozero's mock pins for the encoders and the H-bridge."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright.app.cli import main
from upright.drivers._extras import DriverMissingError, require
from upright.drivers.battery import INA219, FixedBattery
from upright.drivers.mpu6050 import MPU6050Driver
from upright.errors import ParameterError, UprightError
from upright.runtime import HardwareBackend, Runtime, SensorTimeoutError, VirtualClock, Watchdog

G = 9.80665


class FakeMPU6050Bus:
    """An I²C bus with one MPU-6050 at ``address``; its data registers follow ``accel_g`` (the
    specific force on the part's x, y, z, in g) and ``gyro_dps`` (°/s) while it is awake."""

    def __init__(self, address: int = 0x68) -> None:
        self.address = address
        self.registers = self._reset_values()
        self.writes: list[tuple[int, int]] = []
        self.accel_g = np.array([0.0, 0.0, 1.0])
        self.gyro_dps = np.zeros(3)
        self.temperature = 25.0
        self.fail = False

    @staticmethod
    def _reset_values() -> bytearray:
        registers = bytearray(128)
        registers[0x6B] = 0x40  # PWR_MGMT_1: SLEEP
        registers[0x75] = 0x68  # WHO_AM_I
        return registers

    def _check(self, address: int) -> None:
        if self.fail or address != self.address:
            raise OSError(121, "Remote I/O error")  # what Linux says when no one ACKs

    def write_byte_data(self, address: int, register: int, value: int) -> None:
        self._check(address)
        self.writes.append((register, value))
        if register == 0x6B and value & 0x80:  # DEVICE_RESET: every register to its reset value
            self.registers = self._reset_values()
            return
        self.registers[register] = value

    def read_byte_data(self, address: int, register: int) -> int:
        self._check(address)
        return self.registers[register]

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]:
        self._check(address)
        if not self.registers[0x6B] & 0x40:  # awake: the sensors' registers are sampled
            accel_lsb = 16384 >> (self.registers[0x1C] >> 3 & 3)
            gyro_lsb = (131.0, 65.5, 32.8, 16.4)[self.registers[0x1B] >> 3 & 3]
            words = [*(self.accel_g * accel_lsb), (self.temperature - 36.53) * 340,
                     *(self.gyro_dps * gyro_lsb)]
            for i, word in enumerate(words):
                value = int(np.clip(round(word), -32768, 32767)) & 0xFFFF
                self.registers[0x3B + 2 * i] = value >> 8
                self.registers[0x3C + 2 * i] = value & 0xFF
        return list(self.registers[register:register + length])


def started(bus: FakeMPU6050Bus, **options: Any) -> MPU6050Driver:
    driver = MPU6050Driver(bus, sleep=lambda s: None, calibration_samples=20, **options)
    driver.start()
    return driver


def test_start_up_writes_the_registers_in_the_datasheets_order() -> None:
    bus = FakeMPU6050Bus()
    started(bus, bandwidth=44, gyro_range=1000, accel_range=8)
    assert bus.writes == [(0x6B, 0x80), (0x6B, 0x01), (0x1A, 3), (0x19, 0), (0x1B, 2 << 3),
                          (0x1C, 2 << 3)]
    assert bus.registers[0x6B] == 0x01  # awake, PLL clock


@pytest.mark.parametrize(("gyro_range", "accel_range"), [(250, 2), (500, 4), (2000, 16)])
def test_readings_are_scaled_to_si_on_the_bodys_axes(gyro_range: int,
                                                     accel_range: int) -> None:
    bus = FakeMPU6050Bus()
    driver = started(bus, gyro_range=gyro_range, accel_range=accel_range)
    theta, rate = math.radians(12.0), 37.0  # leaning towards −x, and still going
    bus.accel_g = np.array([math.sin(theta), 0.0, math.cos(theta)])
    bus.gyro_dps = np.array([0.0, rate, 0.0])
    a_fwd, a_up, theta_dot = driver.read()
    lsb_g = 1.0 / (16384 >> (accel_range.bit_length() - 2))
    assert a_fwd == pytest.approx(G * math.sin(theta), abs=G * lsb_g)
    assert a_up == pytest.approx(G * math.cos(theta), abs=G * lsb_g)
    assert math.atan2(a_fwd, a_up) == pytest.approx(theta, abs=1e-3)
    assert theta_dot == pytest.approx(math.radians(rate), abs=math.radians(0.07))


def test_the_mounting_maps_the_parts_axes_to_the_bodys() -> None:
    bus = FakeMPU6050Bus()
    # the board on its side: its −y points forward, its +x up; a lean to −x turns about −z
    driver = started(bus, forward="-y", up="+x", pitch="-z")
    bus.accel_g = np.array([0.9, -0.3, 0.0])
    bus.gyro_dps = np.array([0.0, 0.0, -20.0])
    a_fwd, a_up, theta_dot = driver.read()
    assert a_fwd == pytest.approx(0.3 * G, abs=1e-3) and a_up == pytest.approx(0.9 * G, abs=1e-3)
    assert theta_dot == pytest.approx(math.radians(20.0), abs=math.radians(0.05))
    with pytest.raises(ParameterError, match="three different axes"):
        MPU6050Driver(bus, forward="+x", up="+x", pitch="+y")
    with pytest.raises(ParameterError, match='an axis "\\+x"'):
        MPU6050Driver(bus, up="z")


def test_twos_complement_and_full_scale() -> None:
    bus = FakeMPU6050Bus()
    driver = started(bus, gyro_range=500)
    bus.gyro_dps = np.array([0.0, -600.0, 0.0])  # beyond ±500 °/s: the part saturates
    assert driver.read()[2] == pytest.approx(math.radians(-32768 / 65.5))
    bus.gyro_dps = np.array([0.0, -1.0, 0.0])
    assert driver.read()[2] == pytest.approx(math.radians(round(-65.5) / 65.5))


def test_the_gyro_is_calibrated_at_start_up_and_a_moving_robot_is_refused() -> None:
    bus = FakeMPU6050Bus()
    bus.gyro_dps = np.array([1.5, -0.7, 2.2])  # the part's zero-rate offsets
    driver = started(bus)
    np.testing.assert_allclose(np.degrees(driver.gyro_bias), [1.5, -0.7, 2.2], atol=0.02)
    assert driver.read()[2] == pytest.approx(0.0, abs=math.radians(0.02))
    moving = FakeMPU6050Bus()
    turning = iter(np.linspace(0.0, 30.0, 40))

    def read(address: int, register: int, length: int) -> list[int]:
        moving.gyro_dps = np.array([0.0, next(turning), 0.0])
        return FakeMPU6050Bus.read_i2c_block_data(moving, address, register, length)

    moving.read_i2c_block_data = read  # type: ignore[method-assign]
    with pytest.raises(UprightError, match="the robot moved; hold it still"):
        started(moving)


def test_a_wrong_part_a_missing_part_and_a_bus_that_stops_answering() -> None:
    other = FakeMPU6050Bus()
    other.registers[0x75] = 0x12
    with pytest.raises(UprightError, match="WHO_AM_I reads 0x12, expected 0x68"):
        started(other)
    with pytest.raises(SensorTimeoutError, match="no answer on the I²C bus"):
        started(FakeMPU6050Bus(address=0x69))  # the driver asks 0x68
    bus = FakeMPU6050Bus()
    driver = started(bus)
    bus.fail = True
    with pytest.raises(SensorTimeoutError, match="MPU-6050 read failed"):
        driver.read()


class Encoder:
    def __init__(self) -> None:
        self.value = 0.0

    def angle(self) -> float:
        return self.value


class Motors:
    def __init__(self) -> None:
        self.duties: list[float] = []
        self.stops = 0

    def write(self, duty: float) -> None:
        self.duties.append(duty)

    def stop(self) -> None:
        self.stops += 1


class Hold:
    """A controller that asks a fixed duty."""

    def reset(self) -> None:
        pass

    def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
        return np.array([[0.25]])


class Estimate:
    """The accelerometer's tilt and the gyro's rate; the last estimate when they are missing
    (as a filter predicts through a dropout)."""

    def reset(self, x0: Any) -> None:
        self.x = np.zeros(4)

    def step(self, y: Any, u: float, dt: float) -> Any:
        if np.isfinite(y[:3]).all():
            self.x = np.array([0.0, 0.0, math.atan2(y[0], y[1]), y[2]])
        return self.x


def test_the_hardware_backend_through_the_runtime_stops_when_the_imu_goes_quiet() -> None:
    bus = FakeMPU6050Bus()
    imu = MPU6050Driver(bus, sleep=lambda s: None, calibration_samples=10)
    motors = Motors()
    backend = HardwareBackend(imu, [Encoder(), Encoder()], motors, FixedBattery(11.1))
    clock = VirtualClock()

    class Unplug(Hold):
        k = 0

        def reset(self) -> None:  # the runtime resets after its warm-up step
            self.k = 0

        def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
            self.k += 1
            if self.k == 100:
                bus.fail = True  # a loose wire at tick 100
            return super().step(x_hat, dt, bounds)

    runtime = Runtime(backend, Estimate(), Unplug(), rate=200.0, clock=clock,
                      watchdog=Watchdog(sensor_timeout=0.015))
    run = runtime.run(2.0)
    assert run.reason.startswith("sensor timeout: no IMU reading for 15 ms")
    assert run.ticks == 102  # readings at ticks 0–99; 100, 101 and 102 silent: 15 ms
    assert motors.duties == [0.25] * 102  # the silent ticks 100, 101 ran on the last estimate
    assert motors.stops >= 2  # at start-up, at the trip (and at the end)
    assert np.isnan(run.y[100:, :3]).all() and np.isfinite(run.y[:100]).all()


def test_encoders_and_h_bridge_on_mock_gpio() -> None:
    gpiozero = pytest.importorskip("gpiozero")
    from gpiozero.pins.mock import MockFactory, MockPWMPin

    from upright.drivers.gpio import HBridge, QuadratureEncoder

    previous = gpiozero.Device.pin_factory
    gpiozero.Device.pin_factory = factory = MockFactory(pin_class=MockPWMPin)
    try:
        encoder = QuadratureEncoder([17, 27], counts_per_rev=100)
        a, b = factory.pin(17), factory.pin(27)
        a.drive_low()  # the pull-ups start the pins high: from both low, counted from here
        b.drive_low()
        start = encoder.steps
        for _ in range(26):  # 26 quadrature cycles, A leading B
            for va, vb in ((1, 0), (1, 1), (0, 1), (0, 0)):
                (a.drive_high if va else a.drive_low)()
                (b.drive_high if vb else b.drive_low)()
        assert encoder.steps - start == 104  # every edge of both channels: 4 a cycle
        assert encoder.angle() == pytest.approx((start + 104) * 2 * math.pi / 100)
        for _ in range(3):  # three cycles back, B leading A
            for va, vb in ((0, 1), (1, 1), (1, 0), (0, 0)):
                (a.drive_high if va else a.drive_low)()
                (b.drive_high if vb else b.drive_low)()
        assert encoder.steps - start == 104 - 12
        mirrored = QuadratureEncoder([19, 26], counts_per_rev=100, sign=-1.0)
        factory.pin(19).drive_low()  # A's edge with B high (the pull-up): one step
        assert abs(mirrored.steps) == 1 and mirrored.angle() == pytest.approx(
            -mirrored.steps * 2 * math.pi / 100)
        bridge = HBridge([[5, 6, 12], [20, 21, 13]], frequency=20000)
        bridge.write(0.4)
        assert (factory.pin(5).state, factory.pin(6).state) == (True, False)
        assert (factory.pin(20).state, factory.pin(21).state) == (False, True)  # mirrored
        assert factory.pin(12).state == pytest.approx(0.4)
        assert factory.pin(13).state == pytest.approx(0.4)
        bridge.write(-2.0)  # clipped
        assert factory.pin(12).state == pytest.approx(1.0) and factory.pin(6).state
        bridge.stop()
        assert factory.pin(12).state == 0 and not factory.pin(5).state
        assert not factory.pin(6).state
    finally:
        gpiozero.Device.pin_factory.close()
        gpiozero.Device.pin_factory = previous


def test_the_ina219_bus_voltage_register() -> None:
    class Bus:
        def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]:
            assert (address, register, length) == (0x40, 0x02, 2)
            raw = round(11.84 / 0.004) << 3 | 0b010  # CNVR set, OVF clear
            return [raw >> 8, raw & 0xFF]

    assert INA219(Bus()).voltage() == pytest.approx(11.84)


def test_a_driver_whose_extra_is_missing_names_the_pip_install(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "smbus2", None)  # import smbus2 → ImportError
    with pytest.raises(DriverMissingError, match=r"pip install 'upright\[hardware\]'"):
        require("smbus2", "MPU-6050")
    config = tmp_path / "robot.toml"
    config.write_text("[sensors.imu]\n[sensors.encoder]\n[hardware]\n")
    assert main(["run", str(config), "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["upright: error: the MPU-6050 driver needs the smbus2 package, which is "
                   "not installed: pip install 'upright[hardware]'"]


# -- the robot that turns: the yaw gyro, each encoder, a duty a wheel ---------------------------
class WheelMotors(Motors):
    def __init__(self) -> None:
        super().__init__()
        self.pairs: list[list[float]] = []

    def write_each(self, duties: Any) -> None:
        self.pairs.append(list(duties))


def test_the_yaw_gyro_is_the_rate_about_the_bodys_up_axis() -> None:
    bus = FakeMPU6050Bus()
    # the board on its side as above: +x up, so a left turn (counter-clockwise from above)
    # is a positive rate about the part's +x
    driver = started(bus, forward="-y", up="+x", pitch="-z")
    bus.gyro_dps = np.array([45.0, 0.0, -20.0])
    a_fwd, a_up, theta_dot, yaw = driver.read_turning()
    assert yaw == pytest.approx(math.radians(45.0), abs=math.radians(0.05))
    assert theta_dot == pytest.approx(math.radians(20.0), abs=math.radians(0.05))
    assert (a_fwd, a_up, theta_dot) == driver.read()  # the same burst's numbers


def test_the_turning_robots_hardware_backend_through_the_runtime() -> None:
    from upright.control.drive import DriveController
    from upright.estimate.odometry import Odometry
    from upright.presets import HOBBY, HOBBY_TURNING
    from upright.sense.turning import TurningSensors

    bus = FakeMPU6050Bus()
    imu = MPU6050Driver(bus, sleep=lambda s: None, calibration_samples=10)
    left, right = Encoder(), Encoder()
    motors = WheelMotors()
    backend = HardwareBackend(imu, [left, right], motors, FixedBattery(11.1), turning=True)
    assert backend.channels[3:] == ("gyro_z", "encoder_left", "encoder_right")
    sensors = TurningSensors(imu=HOBBY.imu, encoder=HOBBY.encoder,
                             half_track=HOBBY_TURNING.half_track)
    turning = [0.0]

    class Wheels:  # each wheel's angle as the robot turns on the spot at 30°/s
        def __call__(self, t: float) -> tuple[float, float]:
            bus.gyro_dps = np.array([0.0, 0.0, 30.0])  # after the start-up calibration
            turning[0] = math.radians(30.0) * t * HOBBY_TURNING.half_track / 0.04
            left.value, right.value = -turning[0], turning[0]
            return (0.0, math.radians(30.0))

    runtime = Runtime(backend, Odometry(sensors, HOBBY_TURNING, 200.0),
                      DriveController(HOBBY_TURNING), rate=200.0, clock=VirtualClock(),
                      reference=Wheels(), x0=np.zeros(6))
    run = runtime.run(1.0)
    assert run.status == "completed" and run.y.shape[1] == 6
    assert np.isfinite(run.y).all()
    np.testing.assert_allclose(run.y[-1, 3], math.radians(30.0), atol=math.radians(0.05))
    assert run.y[-1, 4] == -run.y[-1, 5] != 0.0  # each wheel its own channel, not their mean
    # the estimate turns with the gyro and the wheels; the duties differ between the wheels
    assert run.x_hat[-1, 4] == pytest.approx(math.radians(30.0) * run.t[-1], abs=0.02)
    pairs = np.array(motors.pairs)
    assert pairs.shape == (run.ticks, 2) and np.abs(pairs).max() <= 1.0
    assert np.abs(pairs[:, 0] - pairs[:, 1]).max() > 0.01
    with pytest.raises(ParameterError, match="two, left and right"):
        HardwareBackend(imu, [left], motors, turning=True)


def test_the_h_bridge_drives_each_wheel_at_its_duty_on_mock_gpio() -> None:
    gpiozero = pytest.importorskip("gpiozero")
    from gpiozero.pins.mock import MockFactory, MockPWMPin

    from upright.drivers.gpio import HBridge

    previous = gpiozero.Device.pin_factory
    gpiozero.Device.pin_factory = factory = MockFactory(pin_class=MockPWMPin)
    try:
        bridge = HBridge([[5, 6, 12], [20, 21, 13]], frequency=20000)
        bridge.write_each([0.3, 0.7])  # left slower: a left turn
        assert (factory.pin(5).state, factory.pin(6).state) == (True, False)
        assert (factory.pin(20).state, factory.pin(21).state) == (False, True)  # mirrored
        assert factory.pin(12).state == pytest.approx(0.3)
        assert factory.pin(13).state == pytest.approx(0.7)
        bridge.write_each([-0.2, 3.0])  # backwards on the left, clipped on the right
        assert factory.pin(6).state and factory.pin(12).state == pytest.approx(0.2)
        assert factory.pin(13).state == pytest.approx(1.0)
    finally:
        gpiozero.Device.pin_factory.close()
        gpiozero.Device.pin_factory = previous
