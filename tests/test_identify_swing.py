"""The swing, identified against the simulator's hung robot whose parameters the identifier does
not see (hidden truth): random robots across a hobby range, the MPU-6050's noise, bias and
scale error, the hang's own friction, a second swing with a known mass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from upright import ParameterError
from upright.identify.swing import fit_swing, identify_swing
from upright.plants.wheeled import WheeledRobot
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder
from upright.sim.experiments import simulate_swing

RATE = 200.0


def suite(robot: WheeledRobot) -> SensorSuite:
    return SensorSuite(imu=MPU6050(height=0.1),
                       encoder=WheelEncoder(48, robot.gear_ratio, robot.wheel_radius))


def random_robot(rng: np.random.Generator) -> WheeledRobot:
    m, l = rng.uniform(0.4, 2.5), rng.uniform(0.05, 0.25)
    return WheeledRobot(body_mass=m, com_height=l, body_inertia=m * l * l * rng.uniform(0.2, 1.0),
                        wheel_radius=rng.uniform(0.03, 0.06), wheel_mass=rng.uniform(0.05, 0.3),
                        rotor_inertia=rng.uniform(5e-8, 1e-6), gear_ratio=rng.uniform(20, 100))


def swings(seed: int, seconds: float = 7.0) -> tuple[WheeledRobot, list, dict]:
    rng = np.random.default_rng(seed)
    robot = random_robot(rng)
    hang = {"pivot_viscous": rng.uniform(0.0, 3e-4), "pivot_coulomb": rng.uniform(0.0, 3e-4)}
    angle = math.radians(rng.uniform(12.0, 25.0))
    J = robot.I + robot.body_mass * robot.com_height**2 + turning_with(robot)
    L1 = 9.81 * J / (9.81 * robot.body_mass * robot.com_height)
    added = {"added_mass": rng.uniform(0.1, 0.3), "added_distance": L1 * rng.uniform(1.6, 2.4)}
    sensors = suite(robot)
    assert sensors.encoder is not None
    logs = [simulate_swing(robot, sensors, rate=RATE, seconds=seconds, angle=angle, rng=rng,
                           **hang, **extra) for extra in ({}, added)]
    fits = [fit_swing(log["t"], log["gyro"], encoder=log["encoder"],
                      step=sensors.encoder.radians_per_count) for log in logs]
    return robot, fits, added


def turning_with(robot: WheeledRobot) -> float:
    assert robot.wheel_inertia is not None
    return robot.wheel_inertia + robot.motors * robot.rotor_inertia


def test_two_swings_find_the_com_height_and_inertia_and_their_intervals_hold() -> None:
    covered = {"com_height": 0, "body_inertia": 0}
    worst = {"com_height": 0.0, "body_inertia": 0.0}
    for seed in range(50):
        robot, (bare, loaded), added = swings(seed)
        found = {e.name: e for e in identify_swing(bare, body_mass=robot.body_mass,
                                                   turning_with=turning_with(robot),
                                                   loaded=loaded, **added)}
        for name, truth in (("com_height", robot.com_height), ("body_inertia", robot.I)):
            estimate = found[name]
            assert estimate.value is not None, (seed, estimate)
            worst[name] = max(worst[name], abs(estimate.value / truth - 1))
            covered[name] += estimate.covers(truth)
        assert bare.r2 > 0.999
        assert all("full scale" in warning for warning in bare.warnings), bare.warnings
    # within 3% and the 95% intervals hold the truth in ≥ 90% of the seeds
    print(covered, worst)
    assert max(worst.values()) < 0.03, worst
    assert min(covered.values()) >= 45, (covered, worst)


def test_one_swing_with_a_measured_com_height_gives_the_inertia() -> None:
    robot, (bare, _), _ = swings(7)
    found = {e.name: e for e in identify_swing(bare, body_mass=robot.body_mass,
                                               turning_with=turning_with(robot),
                                               com_height=robot.com_height)}
    assert "com_height" not in found
    assert found["body_inertia"].value == pytest.approx(robot.I, rel=0.01)
    with pytest.raises(ParameterError, match="com_height"):
        identify_swing(bare, body_mass=robot.body_mass, turning_with=0.0)


def test_a_mass_at_the_equivalent_length_teaches_nothing_and_says_so() -> None:
    """A mass at the bare swing's length L₁ leaves the period as it was, so the height cannot
    be read. At L₁ itself the interval said "at most −0.005 m"; at 0.9987 L₁ there was no word
    and l came out 47% low, outside its interval (issue 26, item 6): near L₁ neither l nor I is
    given, and the reason says where to put the mass. At 0.98 L₁ the interval holds again."""
    rng = np.random.default_rng(3)
    robot = random_robot(rng)
    J = robot.I + robot.body_mass * robot.com_height**2 + turning_with(robot)
    L1 = J / (robot.body_mass * robot.com_height)
    for share, given in ((1.0, False), (0.9987, False), (0.995, False), (0.98, True)):
        logs = [simulate_swing(robot, suite(robot), rate=RATE, seconds=8.0, angle=0.3,
                               rng=np.random.default_rng(seed), added_mass=0.2,
                               added_distance=d)
                for seed, d in ((5, 0.0), (6, share * L1))]
        bare, loaded = (fit_swing(log["t"], log["gyro"]) for log in logs)
        found = {e.name: e for e in identify_swing(bare, body_mass=robot.body_mass,
                                                   turning_with=turning_with(robot),
                                                   loaded=loaded, added_mass=0.2,
                                                   added_distance=share * L1)}
        l, inertia = found["com_height"], found["body_inertia"]
        if given:
            assert l.value is not None and l.covers(robot.com_height), (share, l)
        else:
            assert l.value is None and inertia.value is None, (share, l)
            assert "too near the bare swing's length" in l.why and "1.5–2.5 L₁" in l.why


def test_a_log_without_a_swing_is_refused_by_name() -> None:
    quiet = np.zeros(400)
    with pytest.raises(ParameterError, match="swing.gyro"):
        fit_swing(np.arange(400) / RATE, quiet)


def _register_log(robot: WheeledRobot, seed: int, angle_deg: float) -> tuple[dict, dict]:
    """Issue 26, item 1: a swing as a real MPU-6050 logs it, from its register map rather than
    upright's sensor model: the true rate (upright's pendulum, an ideal gyro) into an int16
    register at ±250 °/s (131 LSB per °/s), which saturates at +32767 and −32768, white noise
    of the datasheet's 0.005 °/s/√Hz over the 94 Hz filter, then the start-up calibration's
    bias (0.6 °/s) taken off — so the two rails are neither equal nor symmetric about 0."""
    from dataclasses import replace as swapped

    rng = np.random.default_rng(seed)
    ideal = MPU6050(height=0.1, gyro_range=2000)
    ideal = swapped(ideal, gyro=swapped(ideal.gyro, noise_density=0.0, bias_sigma=0.0,
                                        bias_walk=0.0, scale_sigma=0.0, lsb=0.0))
    sensors = SensorSuite(imu=ideal)
    J = robot.I + robot.body_mass * robot.com_height**2 + turning_with(robot)
    L1 = J / (robot.body_mass * robot.com_height)
    added = {"added_mass": 0.2, "added_distance": 2.0 * L1}
    logs = []
    for extra in ({}, added):
        log = simulate_swing(robot, sensors, rate=RATE, seconds=7.0,
                             angle=math.radians(angle_deg), rng=rng, **extra)
        rate_deg = np.degrees(log["gyro"]) + rng.normal(0.0, 0.005 * math.sqrt(94 * 1.57),
                                                        log["gyro"].size) + 0.6
        raw = np.clip(np.round(rate_deg * 131.0), -32768, 32767)
        logs.append({"t": log["t"], "gyro": np.radians(raw / 131.0 - 0.6)})
    return {"logs": logs, "added": added}, {"clipped": int(np.sum(np.abs(raw) >= 32767))}


def test_a_swing_clipped_at_both_rails_of_the_register_is_fitted_without_them() -> None:
    worst = {"com_height": 0.0, "body_inertia": 0.0}
    clipped_any = 0
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        m, l = rng.uniform(0.4, 1.5), rng.uniform(0.05, 0.09)  # short robots swing fast
        robot = WheeledRobot(body_mass=m, com_height=l, body_inertia=m * l * l * 0.5,
                             wheel_radius=0.04, wheel_mass=0.1, rotor_inertia=3e-7,
                             gear_ratio=40.0)
        made, info = _register_log(robot, seed, angle_deg=38.0)
        clipped_any += info["clipped"] > 0
        bare, loaded = (fit_swing(log["t"], log["gyro"]) for log in made["logs"])
        assert any("full scale" in w for w in bare.warnings), bare.warnings
        found = {e.name: e for e in identify_swing(bare, body_mass=m,
                                                   turning_with=turning_with(robot),
                                                   loaded=loaded, **made["added"])}
        for name, truth in (("com_height", l), ("body_inertia", robot.I)):
            assert found[name].value is not None, (seed, found[name])
            worst[name] = max(worst[name], abs(found[name].value / truth - 1))
    assert clipped_any == 8  # every swing did clip
    assert worst["com_height"] < 0.01 and worst["body_inertia"] < 0.01, worst
