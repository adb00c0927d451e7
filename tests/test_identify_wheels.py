"""The wheels off the ground, identified against the simulator's motors whose constants the
identifier does not see (hidden truth): random gearmotors, batteries that sag, deadbands,
gear friction, quantised encoders, SysId's ramps and steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from upright import ParameterError
from upright.actuate.motors import Battery, DCMotor
from upright.identify.wheels import WheelFit, fit_wheels
from upright.plants.wheeled import WheeledRobot
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder
from upright.sim.experiments import quasistatic_and_dynamic, simulate_wheels_off

RATE = 200.0
SCRIPT = quasistatic_and_dynamic(peak=0.5, ramp=0.1, step=0.4, rest=0.5, hold=1.0)


def experiment(seed: int, deadband: float | None = None) -> tuple[dict, dict, float]:
    """A random robot's wheels-off log, the truth of its constants, and one count (rad)."""
    rng = np.random.default_rng(seed)
    N = rng.uniform(20.0, 80.0)
    K = rng.uniform(0.005, 0.02) * N  # the motor's constant through the gearbox
    motor = DCMotor(resistance=rng.uniform(1.5, 8.0), torque_constant=K,
                    efficiency=rng.uniform(0.5, 0.8), friction_torque=rng.uniform(0.01, 0.1) * K,
                    rated_voltage=12.0,
                    deadband=rng.uniform(0.05, 0.15) if deadband is None else deadband)
    battery = Battery(voltage=rng.uniform(7.4, 12.6), internal_resistance=rng.uniform(0.05, 0.3))
    robot = WheeledRobot(body_mass=1.0, com_height=0.1, wheel_radius=rng.uniform(0.03, 0.06),
                         wheel_mass=rng.uniform(0.05, 0.2), rotor_inertia=rng.uniform(5e-8, 5e-7),
                         gear_ratio=N, gear_friction=rng.uniform(0.0, 2e-3))
    encoder = WheelEncoder(rng.choice([12.0, 48.0]), N, robot.wheel_radius)
    log = simulate_wheels_off(robot, motor, battery, SensorSuite(imu=MPU6050(), encoder=encoder),
                              rate=RATE, script=SCRIPT, rng=rng)
    R, eta, n = motor.resistance, motor.efficiency, robot.motors
    assert robot.wheel_inertia is not None
    J = robot.wheel_inertia + robot.reflected_inertia
    truth = {"kS": R * motor.friction_torque / (eta * K),
             "kV": K + R * robot.gear_friction / (n * eta * K),
             "kA": R * J / (n * eta * K), "deadband": motor.deadband,
             "battery_share": n * battery.internal_resistance / R,
             "breakaway": max(motor.deadband, R * motor.friction_torque / (eta * K)
                              / battery.voltage),
             # the deadband shows when its voltage is past the static friction's
             "visible": motor.deadband * battery.voltage > 1.05 * R * motor.friction_torque
             / (eta * K)}
    return log, truth, encoder.radians_per_count


def fit(log: dict, step: float) -> WheelFit:
    return fit_wheels(log["t"], log["duty"], log["battery"], log["encoder"], step=step)


def test_sysids_constants_are_found_within_5_percent_and_their_intervals_hold() -> None:
    names = ("kS", "kV", "kA", "deadband")
    covered = dict.fromkeys(names, 0)
    worst = dict.fromkeys(names, 0.0)
    visible = 0
    for seed in range(50):
        log, truth, step = experiment(seed)
        result = fit(log, step)
        visible += truth["visible"]
        for name in names:
            estimate = result[name]
            if name == "deadband" and not truth["visible"]:
                continue  # hidden by the static friction: the next test
            assert estimate.value is not None, (seed, estimate)
            worst[name] = max(worst[name], abs(estimate.value / truth[name] - 1))
            covered[name] += estimate.covers(truth[name])
        assert result.rms < 0.5 * step and result.r2 > 0.9999 and not result.warnings
    # within 5%; the 95% intervals hold the truth in at least 90% of the seeds (the
    # deadband: of those where it shows)
    assert max(worst.values()) < 0.05, worst
    assert min(covered[name] for name in ("kS", "kV", "kA")) >= 45, (covered, worst)
    assert covered["deadband"] >= 0.9 * visible, (covered, visible, worst)


def test_a_deadband_below_the_static_friction_cannot_be_seen_and_says_so() -> None:
    log, truth, step = experiment(11, deadband=0.0)
    estimate = fit(log, step)["deadband"]
    assert estimate.value is None and "at most" in estimate.why
    # the bound is where the encoder saw it start: at or a little after the true breakaway
    assert estimate.ci is not None
    assert truth["breakaway"] <= estimate.ci[1] < 2 * truth["breakaway"]


def test_a_log_where_the_wheels_never_turn_is_refused_by_name() -> None:
    t = np.arange(400) / RATE
    with pytest.raises(ParameterError, match="wheels.encoder"):
        fit_wheels(t, np.full(400, 0.3), np.full(400, 12.0), np.zeros(400), step=0.01)
    with pytest.raises(ParameterError, match="wheels.battery"):
        fit_wheels(t, np.full(400, 0.3), np.full(400, math.nan), np.zeros(400), step=0.01)


def quick_wheels(seed: int, latency: float, pwm_levels: int, tau: float = 0.0075
                 ) -> tuple[dict, dict, float]:
    """A random gearmotor whose mechanical time constant k_A / k_V is ``tau`` (a rotor's
    inertia chosen for it), its wheels-off log through a loop that updates the PWM ``latency``
    s after reading the encoder, at ``pwm_levels`` steps (the log holds the applied duty, as
    the exported sketch logs it); the truth, and one count (rad). (benchmarks/study_identify.py
    draws its robots' wheels from it too.)"""
    rng = np.random.default_rng(seed)
    N = rng.uniform(20.0, 80.0)
    K = rng.uniform(0.005, 0.02) * N
    motor = DCMotor(resistance=rng.uniform(1.5, 8.0), torque_constant=K,
                    efficiency=rng.uniform(0.5, 0.8), friction_torque=rng.uniform(0.01, 0.1) * K,
                    rated_voltage=12.0, deadband=rng.uniform(0.05, 0.15))
    battery = Battery(voltage=rng.uniform(7.4, 12.6), internal_resistance=rng.uniform(0.05, 0.3))
    radius, mass = rng.uniform(0.03, 0.06), rng.uniform(0.05, 0.2)
    friction = rng.uniform(0.0, 2e-3)
    R, eta = motor.resistance, motor.efficiency
    bare = WheeledRobot(body_mass=1.0, com_height=0.1, wheel_radius=radius, wheel_mass=mass,
                        rotor_inertia=0.0, gear_ratio=N, gear_friction=friction)
    assert bare.wheel_inertia is not None
    J = tau * bare.motors * eta * K * K / R  # k_A / k_V = R J / (n η K²) = tau
    rotor = max((J - bare.wheel_inertia) / (bare.motors * N * N), 1e-10)
    robot = WheeledRobot(body_mass=1.0, com_height=0.1, wheel_radius=radius, wheel_mass=mass,
                         rotor_inertia=rotor, gear_ratio=N, gear_friction=friction)
    encoder = WheelEncoder(rng.choice([12.0, 48.0]), N, radius)
    log = simulate_wheels_off(robot, motor, battery, SensorSuite(imu=MPU6050(), encoder=encoder),
                              rate=RATE, script=SCRIPT, rng=rng, latency=latency,
                              pwm_levels=pwm_levels)
    assert robot.wheel_inertia is not None
    total = robot.wheel_inertia + robot.reflected_inertia
    truth = {"kA": R * total / (robot.motors * eta * K), "deadband": motor.deadband}
    return log, truth, encoder.radians_per_count


def test_the_loops_latency_and_the_pwms_steps_are_in_the_model() -> None:
    """Issue 26, item 5: a 0.5 ms delay between the encoder's read and the PWM's update added
    3–10% to k_A, which nothing modelled, and an 8-bit PWM's steps moved the deadband outside
    its interval (the log held the commanded duty). With the latency given to the fit and the
    applied duty logged (the exported sketch logs it now), on motors whose mechanical time
    constant is 7.5 ms: k_A within 2.5% (measured over 10 seeds: 1.5% at worst; 9.9% with
    the latency left out) and the intervals of k_A and the deadband holding."""
    held = {"kA": 0, "deadband": 0}
    seeds = range(6)
    for seed in seeds:
        log, truth, step = quick_wheels(seed, 0.0005, 255)
        result = fit_wheels(log["t"], log["duty"], log["battery"], log["encoder"], step=step,
                            latency=0.0005)
        kA, deadband = result["kA"], result["deadband"]
        assert kA.value is not None and deadband.value is not None, seed
        assert kA.value == pytest.approx(truth["kA"], rel=0.025), seed
        held["kA"] += kA.covers(truth["kA"])
        held["deadband"] += deadband.covers(truth["deadband"])
    assert min(held.values()) >= 5, held
    # and what it costs to leave the latency out: k_A reads the lag as inertia
    log, truth, step = quick_wheels(0, 0.0005, 255)
    blind = fit_wheels(log["t"], log["duty"], log["battery"], log["encoder"], step=step)
    assert blind["kA"].value is not None and blind["kA"].value > 1.03 * truth["kA"]
    with pytest.raises(ParameterError, match="latency"):
        fit_wheels(log["t"], log["duty"], log["battery"], log["encoder"], step=step,
                   latency=0.01)
