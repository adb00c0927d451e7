"""The real robot's chain: PWM mapping as the motor model's inverse, the safety layer, and the
hobby robot balancing through EKF → LQR → PwmMapper → DC motors on a part-charged battery."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from upright import (
    ExtendedKalmanFilter,
    Push,
    RobotFilterModel,
    SensorSuite,
    StateFeedback,
    lqr,
    metrics,
    noise_covariances,
    simulate,
)
from upright.actuate.motors import POLOLU_25D_HP_12V_47, MotorDrive, motor_torque
from upright.actuate.pwm import (
    PwmMapper,
    believed_command,
    damped_model,
    damping,
    duty_model,
)
from upright.actuate.safety import Safety
from upright.interfaces import Bounds
from upright.presets import HOBBY

FREE = Bounds.unbounded(1)


class Constant:
    def __init__(self, value: float) -> None:
        self.value = value
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, x_hat: np.ndarray, dt: float, bounds: Bounds) -> np.ndarray:
        return np.array([[self.value]])


MOTOR = POLOLU_25D_HP_12V_47
Q_MOTOR = np.array([2, MOTOR.resistance, MOTOR.torque_constant, MOTOR.efficiency,
                    MOTOR.friction_torque, math.inf, 0.0, 11.5, 0.0])
C_DAMP = 2 * MOTOR.efficiency * MOTOR.torque_constant ** 2 / MOTOR.resistance


@pytest.mark.parametrize("speed", [-15.0, -3.0, 0.0, 3.0, 12.0])
@pytest.mark.parametrize("command", [-1.5, -0.4, 0.05, 0.6, 1.2])
def test_the_mapper_gives_the_command_less_the_back_emf_damping(speed: float,
                                                               command: float) -> None:
    """Designed on the duty: the duty for u gives the motors' torque u − c ω (friction
    overcome, back-EMF left as damping, c = n η K²/R): no feed-forward of the speed."""
    mapper = PwmMapper(Constant(command), MOTOR, 11.5, 0.04, motors=2)
    low, high = mapper.torque_range(speed)
    d = mapper.duty(command, speed)
    if low <= command <= high:
        expected = command - C_DAMP * speed
        if expected * command > 0 or speed != 0.0:  # at standstill friction holds a push back
            assert motor_torque(Q_MOTOR, d, speed) == pytest.approx(expected, abs=1e-9)
        told = believed_command(mapper.params(), d, speed) - C_DAMP * speed  # less damping
        assert told == pytest.approx(expected, abs=1e-9)
    else:
        assert abs(d) == 1.0  # out of range: full duty towards it
        assert math.copysign(1.0, d) == math.copysign(1.0, command)


def test_the_friction_compensation_follows_the_command_near_standstill() -> None:
    """Below FRICTION_SPEED the compensation takes the command's direction (the estimated
    speed's sign is noise there); above, the wheels'. Regression: it took the sign of the
    estimated speed, cancelled the balance command and the wheels stuck."""
    from upright.actuate.pwm import FRICTION_SPEED

    mapper = PwmMapper(Constant(0.0), MOTOR, 12.0, 0.04, motors=2)
    plain = 0.2 * MOTOR.resistance / (MOTOR.efficiency * MOTOR.torque_constant * 12.0)
    lift = MOTOR.friction_torque * MOTOR.resistance / (MOTOR.efficiency
                                                       * MOTOR.torque_constant * 12.0)
    for speed in (-0.1, -0.5 * FRICTION_SPEED, 0.0, 0.1):  # the command's direction
        assert mapper.duty(0.4, speed) == pytest.approx(plain + lift)
        assert mapper.duty(-0.4, speed) == pytest.approx(-plain - lift)
    assert mapper.duty(0.4, -1.5 * FRICTION_SPEED) == pytest.approx(plain - lift)  # wheels'
    assert mapper.duty(-0.4, 1.5 * FRICTION_SPEED) == pytest.approx(-plain + lift)


def test_the_command_range_is_the_stall_torque_at_standstill() -> None:
    mapper = PwmMapper(Constant(0.0), MOTOR, 12.0, 0.04)
    low, high = mapper.torque_range(0.0)
    assert high == pytest.approx(2 * 15.0 * 9.80665e-2, rel=0.02) and low == -high
    assert mapper.duty(high, 0.0) == pytest.approx(1.0)
    assert mapper.duty(low * (1 - 1e-9), 0.0) == pytest.approx(-1.0)
    # the torque full duty gives still falls with speed: the back-EMF is in the plant
    highs = [motor_torque(Q_MOTOR, 1.0, w) for w in (0.0, 5.0, 10.0, 20.0)]
    assert all(a > b for a, b in itertools.pairwise(highs))


def test_the_damped_model_is_the_motor_driven_robots_jacobian() -> None:
    """damped_model against finite differences of the nonlinear robot driven by the motor
    model at duty u/(β V) (friction off): A and B, to 1e-6."""
    from upright.actuate.pwm import damped_model

    r = HOBBY.robot
    motor = dataclasses.replace(MOTOR, friction_torque=0.0)
    V = 12.0
    beta = 2 * motor.efficiency * motor.torque_constant / motor.resistance
    q = [2, motor.resistance, motor.torque_constant, motor.efficiency, 0.0, math.inf, 0.0, V,
         0.0]

    def f(x: np.ndarray, u: float) -> np.ndarray:
        tau = motor_torque(q, u / (beta * V), x[1] / r.wheel_radius + x[3])
        return np.asarray(r.dynamics(x, [tau]), dtype=np.float64)

    model = damped_model(r, motor, 2)
    eps = 1e-6
    A = np.column_stack([(f(eps * e, 0.0) - f(-eps * e, 0.0)) / (2 * eps) for e in np.eye(4)])
    B = (f(np.zeros(4), eps) - f(np.zeros(4), -eps)) / (2 * eps)
    np.testing.assert_allclose(model.A, A, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(model.B[:, 0], B, rtol=1e-6, atol=1e-9)


def test_duty_model_is_the_torque_model_through_the_motor() -> None:
    r = HOBBY.robot
    model = duty_model(r, HOBBY.motor, 12.0, 2)
    m = HOBBY.motor
    gain = 2 * m.efficiency * m.torque_constant / m.resistance
    np.testing.assert_allclose(model.B, r.linearize().B * gain * 12.0)
    # back-EMF: a speed of the wheels relative to the body brakes like viscous friction
    assert model.A[1, 1] < r.linearize().A[1, 1] and model.A[3, 3] < r.linearize().A[3, 3]


def test_the_tilt_cut_off_stops_within_one_period_and_latches() -> None:
    inner = Constant(0.7)
    safety = Safety(inner, tilt_cutoff=math.radians(30), hold_time=0.02,
                    rearm_tilt=math.radians(5), rearm_time=0.5)
    dt = 0.005
    outputs = []
    for k in range(200):
        tilt = math.radians(40) if 10 <= k < 30 else 0.0  # over the limit on ticks 10–29
        outputs.append(float(safety.step(np.array([[0, 0, tilt, 0]]), dt, FREE)[0, 0]))
    # over for more than 20 ms first at tick 14 (25 ms): off from that very tick
    assert outputs[:14] == [0.7] * 14
    assert outputs[14:130] == [0.0] * 116  # latched while upright again, until re-armed
    assert outputs[130:] == [0.7] * 70     # 0.5 s held upright (ticks 30–129): back on
    trip, rearm = safety.events
    assert (trip.kind, rearm.kind) == ("trip", "rearm")
    assert trip.time == pytest.approx(14 * dt) and "cut-off" in trip.reason
    assert rearm.time == pytest.approx(129 * dt)
    assert inner.resets >= 116  # the controller is reset while disabled (no windup)


def test_non_finite_and_low_battery_cut_offs() -> None:
    safety = Safety(Constant(math.nan))
    assert safety.step(np.zeros((1, 4)), 0.005, FREE)[0, 0] == 0.0
    assert safety.tripped and "not finite" in safety.events[0].reason
    flat = Safety(Constant(0.5), low_battery=10.0)
    flat.measure(9.5)
    assert flat.step(np.zeros((1, 4)), 0.005, FREE)[0, 0] == 0.0
    assert "battery 9.50 V" in flat.events[0].reason


def test_the_hobby_robot_recovers_from_a_push_to_10_degrees() -> None:
    """EKF → LQR on the damped plant → PwmMapper (battery) → two DC motors on an 80 % battery."""
    h = HOBBY
    battery = dataclasses.replace(h.battery, charge=0.8)
    suite = SensorSuite(imu=h.imu, encoder=h.encoder)
    Q, R = noise_covariances(suite, h.robot, h.rate, force_sigma=0.02)
    # the filter models the motors' damping as the design does (DesignConfig.filter_robot)
    modelled = dataclasses.replace(h.robot, gear_friction=damping(h.motor, h.motors))
    ekf = ExtendedKalmanFilter(RobotFilterModel(modelled, suite), Q, R, channels=suite.channels)
    design = lqr(damped_model(h.robot, h.motor, h.motors), [1000, 1, 10, 1], 100.0)
    mapper = PwmMapper(StateFeedback.from_design(design), h.motor, battery.open_circuit,
                       h.robot.wheel_radius, h.motors)
    run = simulate(h.robot, Safety(mapper), x0=[0, 0, 0, 0], duration=6.0, rate=h.rate,
                   sensors=suite, estimator=ekf, seed=1, disturbances=[Push(1.0, 0.7)],
                   actuator=MotorDrive(h.motor, battery, h.robot.wheel_radius, h.motors))
    m = metrics(run)
    assert not run.fell
    assert math.degrees(m.peak_tilt) >= 10.0
    assert abs(run.x[-1, 2]) < math.radians(1.0)
    assert np.all(np.abs(run.u_held) <= 1.0)


def test_safety_trips_are_recorded_in_the_result() -> None:
    """Pushed over: the cut-off stops the motors and the run records when and why."""
    h = HOBBY
    design = lqr(damped_model(h.robot, h.motor, h.motors), [1000, 1, 10, 1], 100.0)
    mapper = PwmMapper(StateFeedback.from_design(design), h.motor, 12.0, h.robot.wheel_radius)
    run = simulate(h.robot, Safety(mapper, tilt_cutoff=math.radians(30)), x0=[0, 0, 0, 0],
                   duration=3.0, disturbances=[Push(0.5, 2.0)],
                   actuator=MotorDrive(h.motor, h.battery, h.robot.wheel_radius))
    events = run.meta["safety_events"]
    assert events[0]["kind"] == "trip" and "cut-off" in events[0]["reason"]
    k = round(events[0]["time"] * 200)
    assert np.all(run.u_held[k:, 0] == 0.0)  # motors off from the tripping tick on
    assert abs(run.x_hat[k, 2]) > math.radians(30)


def test_ignoring_the_voltage_limit_fails_where_the_voltage_aware_mapper_survives() -> None:
    """The same LQR gains (on torque), two ways to PWM: as if the voltage were unlimited
    (duty = τ / stall torque, designed on a plant without the back-EMF damping), and designed
    on the damped plant through PwmMapper (the battery's voltage). A 0.6 N·s push."""
    h = HOBBY
    r, m = h.robot, h.motor
    battery = dataclasses.replace(h.battery, charge=0.8)
    V = battery.open_circuit
    K = lqr(r.linearize(), [1, 1, 10, 1], 1.0).K
    stall = h.motors * m.stall_torque(V)

    class UnlimitedVoltage:
        def reset(self) -> None: ...

        def step(self, x_hat: np.ndarray, dt: float, bounds: Bounds) -> np.ndarray:
            return np.clip(-(x_hat @ K.T) / stall, -1.0, 1.0)

    def pushed(controller: object) -> object:
        return simulate(r, controller, x0=[0, 0, 0, 0], duration=5.0,  # type: ignore[arg-type]
                        disturbances=[Push(0.5, 0.6)],
                        actuator=MotorDrive(m, battery, r.wheel_radius, h.motors))

    naive = pushed(UnlimitedVoltage())
    K_damped = lqr(damped_model(r, m, h.motors), [1, 1, 10, 1], 1.0).K
    aware = pushed(PwmMapper(StateFeedback(K_damped), m, V, r.wheel_radius, h.motors))
    assert naive.fell  # type: ignore[attr-defined]
    assert not aware.fell  # type: ignore[attr-defined]
    assert math.degrees(metrics(aware).peak_tilt) < 15.0  # type: ignore[arg-type]


def test_a_flat_battery_cuts_the_motors() -> None:
    h = HOBBY
    flat = dataclasses.replace(h.battery, charge=0.05)  # 10.0 V open circuit
    design = lqr(damped_model(h.robot, h.motor, h.motors), [1000, 1, 10, 1], 100.0)
    guarded = Safety(PwmMapper(StateFeedback.from_design(design), h.motor, 12.6,
                               h.robot.wheel_radius), low_battery=10.5)
    run = simulate(h.robot, guarded, x0=[0, 0, 0.05, 0], duration=0.5,
                   actuator=MotorDrive(h.motor, flat, h.robot.wheel_radius))
    event = run.meta["safety_events"][0]
    assert event["time"] == 0.0 and "battery 10.04 V below 10.50 V" in event["reason"]
    assert np.all(run.u_held == 0.0)
    assert guarded.inner.voltage == pytest.approx(flat.open_circuit)  # the mapper was told too


def test_every_design_works_on_the_duty_input() -> None:
    from upright import dlqr, place

    model = duty_model(HOBBY.robot, HOBBY.motor, 12.0, 2)
    assert model.input_names == ("duty",)
    continuous = lqr(model, [1, 1, 10, 1], 10.0)
    sampled = dlqr(model, [1, 1, 10, 1], 10.0, 0.005)
    placed = place(model, [-8.0, -6.0, complex(-2, 1), complex(-2, -1)])
    assert np.all(continuous.poles.real < 0) and np.all(np.abs(sampled.poles) < 1)
    np.testing.assert_allclose(np.sort_complex(placed.poles),
                               np.sort_complex(np.array([-8, -6, -2 + 1j, -2 - 1j])), rtol=1e-8)


def test_a_motor_driven_robots_accelerometer_feels_the_motors_torque_not_the_duty() -> None:
    """The sensors are sampled with the accelerations the drive law's torque gives (a duty of
    0.6 is not 0.6 N·m): checked against the accelerometer's formula at three heights."""
    from upright.sense.sampler import SensorSampler
    from upright.sense.sensors import Axis, Imu

    h = HOBBY
    drive = MotorDrive(h.motor, h.battery, h.robot.wheel_radius, h.motors)
    x = np.array([0.0, 0.3, 0.08, -0.5])
    duty = 0.6
    torque = MotorDrive.drive(drive.drive_params(), duty, x[1], x[2], x[3])
    assert abs(torque - duty) > 0.1  # the mistake this test guards against would show
    xdot = h.robot.dynamics(x, [torque])
    for height in (0.05, 0.10, 0.15):
        perfect = Imu(accel=Axis(0.0), gyro=Axis(0.0), height=height)
        suite = SensorSuite(imu=perfect)
        sampler = SensorSampler(h.robot, suite, (), np.random.default_rng(0), drive)
        sampler.reset()
        y = sampler.sample(0.0, x, duty, 0.005)
        g = h.robot.gravity
        a_fwd = xdot[1] * math.cos(x[2]) - height * xdot[3] + g * math.sin(x[2])
        a_up = -xdot[1] * math.sin(x[2]) - height * x[3] ** 2 + g * math.cos(x[2])
        assert y[0] == pytest.approx(a_fwd, abs=1e-9) and y[1] == pytest.approx(a_up, abs=1e-9)


@pytest.mark.parametrize("height", [0.08, 0.10, 0.15])
def test_the_hobby_ekf_holds_the_robot_with_the_imu_near_its_centre_of_mass(
        height: float) -> None:
    from upright.config import parse_config

    config = parse_config({
        "wheeled_robot": {}, "battery": {"charge": 0.8}, "safety": {},
        "lqr": {"Q": [1000.0, 1.0, 10.0, 1.0], "R": 100.0},
        "sensors": {"imu": {"height": height},
                    "encoder": {"counts_per_rev": 48, "gear_ratio": 46.85,
                                "wheel_radius": 0.04}},
        "estimator": {"force_sigma": 0.02}, "scenario": {"duration": 6.0},
        "disturbance": [{"kind": "push", "time": 3.0, "impulse": 0.3}]})
    run = config.run("lqr")
    assert run.status == "completed", run.reason
    # measured 0.44°, 0.59°, 0.78° at the three heights (0.44–0.54° before the IMU's noise was
    # the DLPF's, with 11% more variance; at 0.15 m 0.54–0.84° over seeds 0–7, against
    # 0.48–0.74° then): the push's transient is most of it (0.02–0.09° RMS before it), where
    # the EKF loses some of the tilt while the push's acceleration reaches the accelerometer
    assert metrics(run).estimation_rms[2] < math.radians(1.0)
