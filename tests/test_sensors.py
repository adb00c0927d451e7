"""Sensor models against physics: gravity at rest, the IMU point's acceleration, encoder signs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from upright import Push, Robot, StateFeedback, lqr, simulate
from upright.errors import ParameterError
from upright.estimate.filters import PassThrough
from upright.estimate.kalman import ExtendedKalmanFilter, RobotFilterModel, noise_covariances
from upright.sense.dlpf import ENBW
from upright.sense.sensors import MPU6050, Axis, FullState, Imu, SensorSuite, WheelEncoder

DEG = math.pi / 180
NOISY = Imu(accel=Axis(400e-6 * 9.80665), gyro=Axis(0.005 * DEG), height=0.1, bandwidth=94.0)


@pytest.mark.parametrize("theta", [0.0, 0.1, -0.3, 1.0])
def test_at_rest_the_accelerometer_reads_gravity(theta: float) -> None:
    suite = SensorSuite(imu=NOISY)
    rng = np.random.default_rng(3)
    state = suite.reset(rng)
    x = np.array([0.0, 0.0, theta, 0.0])
    y = np.array([suite.sample(0.0, x, np.zeros(4), 9.81, 0.005, rng, state)
                  for _ in range(4000)])
    sigma = NOISY.accel.sigma(NOISY.bandwidth)
    np.testing.assert_allclose(y[:, 0].mean(), 9.81 * math.sin(theta), atol=4 * sigma / 63)
    np.testing.assert_allclose(y[:, 1].mean(), 9.81 * math.cos(theta), atol=4 * sigma / 63)
    assert y[:, 0].std() == pytest.approx(sigma, rel=0.05)
    assert math.atan2(y[:, 0].mean(), y[:, 1].mean()) == pytest.approx(theta, abs=1e-3)


def test_during_a_run_the_accelerometer_feels_the_imu_points_acceleration(
        seed_robot: Robot) -> None:
    """Specific force = p̈ − g of the IMU point p = (x − h sin θ, h cos θ), projected on the
    body axes; p̈ by finite differences of the simulated motion."""
    h = NOISY.height
    suite = SensorSuite(imu=NOISY)
    design = lqr(seed_robot.linearize(), [1, 1, 10, 1], 1)
    S = 40
    Q, R = noise_covariances(suite, seed_robot, 200.0)
    ekf = ExtendedKalmanFilter(RobotFilterModel(seed_robot, suite), Q, R,
                               channels=suite.channels)
    run = simulate(seed_robot, StateFeedback.from_design(design), x0=[0, 0, 0.2, 0],
                   duration=3.0, rate=200.0, substeps=S, sensors=suite, estimator=ekf,
                   disturbances=[Push(1.0, 0.3)], seed=5)
    assert run.y.shape == (600, 3)
    px = run.x[:, 0] - h * np.sin(run.x[:, 2])
    py = h * np.cos(run.x[:, 2])
    dt = run.t[1] - run.t[0]
    errors = []
    for k in range(2, run.tk.size):
        g = k * S  # the sample at t_k sees the force of the period before: difference from the left
        if abs(run.tk[k] - 1.0) < 0.02:
            continue  # the push: the motion has a kink there
        ax = (px[g] - 2 * px[g - 1] + px[g - 2]) / dt**2
        ay = (py[g] - 2 * py[g - 1] + py[g - 2]) / dt**2
        th = run.x[g, 2]
        f = np.array([ax, ay + 9.81])
        fwd = f @ [math.cos(th), math.sin(th)]
        up = f @ [-math.sin(th), math.cos(th)]
        errors.append(run.y[k, :2] - [fwd, up])
    errors = np.array(errors)
    sigma = NOISY.accel.sigma(NOISY.bandwidth)
    assert np.all(np.abs(errors.mean(axis=0)) < sigma / 5)
    np.testing.assert_allclose(errors.std(axis=0), sigma, rtol=0.15)
    np.testing.assert_allclose(run.y[:, 2], run.diagnostics["x_true"][:, 3],
                               atol=6 * NOISY.gyro.sigma(94.0))


def test_encoder_sign_and_scale() -> None:
    enc = WheelEncoder(counts_per_rev=48, gear_ratio=47.0, wheel_radius=0.04)
    per_count = 2 * math.pi / (48 * 47)
    # rolling without tilting: the wheel turns x/r
    assert enc.counts(np.array([0.1, 0, 0, 0])) == round(0.1 / 0.04 / per_count)
    assert enc.counts(np.array([-0.1, 0, 0, 0])) == -round(0.1 / 0.04 / per_count)
    # tilting without rolling: the motor (on the body) turns against the wheel by θ
    assert enc.counts(np.array([0, 0, 0.2, 0])) == round(0.2 / per_count)
    rail = WheelEncoder(counts_per_rev=1000, wheel_radius=0.01, mount="rail")
    assert rail.counts(np.array([0.0, 0, 0.5, 0])) == 0
    assert rail.counts(np.array([0.05, 0, 0.5, 0])) == round(0.05 / (2 * math.pi * 0.01 / 1000))


def test_quantisation_clipping_bias_and_scale_come_from_the_generator() -> None:
    imu = MPU6050(calibrated=False)
    suite = SensorSuite(imu=imu, encoder=WheelEncoder())
    rng = np.random.default_rng(11)
    state = suite.reset(rng)
    x = np.array([0.0, 0.0, 0.0, 10.0])  # 573 °/s: beyond ±250 °/s
    y = suite.sample(0.0, x, np.zeros(4), 9.81, 0.005, rng, state)
    # the int16 register's rails, one count apart (issue 26: +32767 and −32768 counts)
    assert round(y[2] / imu.gyro.lsb) == 32767
    assert abs(y[0] / imu.accel.lsb - round(y[0] / imu.accel.lsb)) < 1e-6  # whole LSBs
    again = SensorSuite(imu=imu, encoder=WheelEncoder())
    rng2 = np.random.default_rng(11)
    other = again.reset(rng2)
    assert np.array_equal(again.sample(0.0, x, np.zeros(4), 9.81, 0.005, rng2, other), y)
    assert other.gyro_bias == state.gyro_bias != 0.0
    down = suite.sample(0.005, -x, np.zeros(4), 9.81, 0.005, rng, state)
    assert round(down[2] / imu.gyro.lsb) == -32768


def test_faults_are_injected_per_channel() -> None:
    suite = SensorSuite(imu=NOISY, encoder=WheelEncoder(), dropouts={"gyro": [(0.1, 0.2)]},
                        stuck={"accel_fwd": [(0.3, 0.4)]}, outliers={"encoder": [(0.5, 99.0)]})
    rng = np.random.default_rng(0)
    state = suite.reset(rng)
    ys = {round(t, 3): suite.sample(t, np.array([0, 0, 0.01 * t, 0]), np.zeros(4), 9.81, 0.005,
                                    rng, state) for t in np.arange(0, 0.6, 0.005)}
    assert math.isnan(ys[0.15][2]) and math.isfinite(ys[0.25][2])
    assert ys[0.3][0] == ys[0.35][0] == ys[0.395][0] == ys[0.295][0]
    assert ys[0.5][3] == 99.0 and ys[0.505][3] != 99.0


@pytest.mark.parametrize(("make", "match"), [
    (lambda: Axis(noise_density=-1.0), "^noise_density = -1.0"),
    (lambda: Axis(noise_density=1.0, bias_walk=-0.1), "^bias_walk"),
    (lambda: WheelEncoder(counts_per_rev=0), "^counts_per_rev"),
    (lambda: WheelEncoder(mount="axle"), "^mount"),  # type: ignore[arg-type]
    (lambda: SensorSuite(), "^sensors"),
    (lambda: SensorSuite(imu=NOISY, full_state=FullState()), "^sensors"),
    (lambda: SensorSuite(imu=NOISY, dropouts={"compass": [(0, 1)]}), "^fault channel"),
])
def test_bad_sensor_parameters(make: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        make()  # type: ignore[operator]


def test_a_bandwidth_the_loop_cannot_sample_is_refused(seed_robot: Robot) -> None:
    suite = SensorSuite(imu=MPU6050(bandwidth=260.0), encoder=WheelEncoder())
    with pytest.raises(ParameterError, match=r"^imu\.bandwidth = 260.0.*100 Hz"):
        simulate(seed_robot, StateFeedback(np.zeros(4)), x0=[0, 0, 0, 0], duration=1.0,
                 rate=200.0, sensors=suite, estimator=PassThrough())


def test_a_suite_is_a_description_valid_from_construction_and_a_run_is_its_state() -> None:
    """Nothing of a run lives in the suite: two runs from one suite do not share their draws,
    and a suite never reset still describes its channels and parameters."""
    import dataclasses

    suite = SensorSuite(imu=MPU6050(calibrated=False), encoder=WheelEncoder())
    assert suite.channels == ("accel_fwd", "accel_up", "gyro", "encoder")
    assert suite.imu_params.shape == (4, 3) and suite.encoder_params[0] == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        suite.imu = None  # type: ignore[misc]
    a, b = suite.reset(np.random.default_rng(1)), suite.reset(np.random.default_rng(2))
    assert a.gyro_bias != b.gyro_bias
    x = np.zeros(4)
    before = b.bias.copy()
    suite.sample(0.0, x, np.zeros(4), 9.81, 0.005, np.random.default_rng(0), a)
    assert np.array_equal(b.bias, before)  # sampling run a leaves run b as it was


def test_the_mpu6050s_ranges_are_the_datasheets() -> None:
    """Issue 25: the simulated part was fixed at ±250 °/s and ±2 g while the exported sketch
    and the Pi's driver set ±500 °/s and ±4 g. Each range now has the Product Specification's
    sensitivity (rev 3.4, tables 6.1 and 6.2); the default is the part's reset value, and the
    firmware sets the part to the config's (test_export)."""
    from upright.sense.sensors import MPU6050

    deg, g = math.pi / 180.0, 9.80665
    for rng, lsb in ((250, 131.0), (500, 65.5), (1000, 32.8), (2000, 16.4)):
        part = MPU6050(gyro_range=rng)
        assert part.gyro.full_scale == pytest.approx(rng * deg, rel=1.5e-3)  # the range,
        assert part.gyro.full_scale == pytest.approx(32768 * deg / lsb)  # as the register has it
        assert part.gyro.lsb == pytest.approx(deg / lsb)
    for rng, lsb in ((2, 16384.0), (4, 8192.0), (8, 4096.0), (16, 2048.0)):
        part = MPU6050(accel_range=rng)
        assert part.accel.full_scale == pytest.approx(rng * g, rel=1e-4)
        assert part.accel.lsb == pytest.approx(g / lsb, rel=1e-4)
    default = MPU6050()
    assert default.gyro.full_scale == pytest.approx(250 * deg, rel=1e-3)
    assert default.accel.full_scale == pytest.approx(2 * g, rel=1e-4)
    with pytest.raises(ParameterError, match="gyro_range"):
        MPU6050(gyro_range=300)


def test_a_run_whose_gyro_clipped_says_so(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The hobbyist's lighter, lower robot (0.6 kg, 8 cm) knocked by the hobby push turns
    faster than ±250 °/s: at that range (the default) the run says the gyro clipped and for
    how long; at ±500 °/s it does not clip."""
    import tomllib

    from upright.app.template import config_template
    from upright.config import parse_config
    from upright.sim.metrics import clipping_sentence, sensor_clipping

    data = tomllib.loads(config_template("hobby"))
    data["wheeled_robot"].update(body_mass=0.6, com_height=0.08)
    narrow = {**data, "sensors": {**data["sensors"],
                                  "imu": {**data["sensors"]["imu"], "gyro_range": 250}}}
    data = {**data, "sensors": {**data["sensors"],
                                "imu": {**data["sensors"]["imu"], "gyro_range": 500}}}
    run = parse_config(narrow).run("lqr")
    clipped = sensor_clipping(run)
    assert clipped["gyro"] > 0.0  # seconds at ±250 °/s
    fastest = math.degrees(float(np.abs(run.x[:, 3]).max()))
    assert fastest > 250.0  # the body did turn faster than the part reads
    sentence = clipping_sentence(run)
    assert sentence is not None and "gyro at its ±250 °/s full scale" in sentence
    assert f"{1e3 * clipped['gyro']:.0f} ms" in sentence
    wide = parse_config(data).run("lqr")
    assert "gyro" not in sensor_clipping(wide) and np.abs(wide.x[:, 3]).max() < math.radians(500)


@pytest.mark.parametrize(("rate", "bandwidth"), [(500, 94), (200, 44), (1000, 184), (400, 94)])
def test_the_imu_noise_is_the_parts_filtered_and_read_at_the_loops_rate(rate: int,
                                                                         bandwidth: int) -> None:
    """Issue 26: the simulated IMU drew independent samples of σ = density·√bandwidth, so a
    500 Hz loop behind a 94 Hz DLPF saw white noise where the part's readings share most of
    theirs (lag-one correlation 0.65) and 2.7× less power at low frequency. Its noise is the
    DLPF's read-out now: the autocovariance of the part modelled from its datasheet
    (tests/mpu6050_part.py: 1 kHz sampling, scipy's Butterworth, decimation) at lags 0–3.
    (400 Hz does not divide the part's 1 kHz: the continuous filter read at 2.5 ms.)"""
    from .mpu6050_part import GYRO_DENSITY, filtered_noise

    imu = MPU6050(bandwidth=bandwidth)
    quiet = Imu(accel=imu.accel, gyro=replace(imu.gyro, lsb=0.0, bias_walk=0.0),
                height=imu.height, bandwidth=bandwidth)
    suite = SensorSuite(imu=quiet)
    rng = np.random.default_rng(5)
    state = suite.reset(rng)
    x = np.zeros(4)
    n = 60000
    gyro = np.array([suite.sample(k / rate, x, x, 9.81, 1.0 / rate, rng, state)[2]
                     for k in range(n)])[50:]
    gyro -= gyro.mean()

    def acf(v: np.ndarray) -> np.ndarray:
        return np.array([np.mean(v[: v.size - j] * v[j:]) for j in range(4)])

    ours = acf(gyro)
    if 1000 % rate == 0:
        part = filtered_noise(np.random.default_rng(6), n / rate, rate, bandwidth,
                              GYRO_DENSITY)
        theirs = acf(part)
        assert ours[0] == pytest.approx(theirs[0], rel=0.05)
        np.testing.assert_allclose(ours[1:] / ours[0], theirs[1:] / theirs[0], atol=0.03)
    else:
        assert ours[0] == pytest.approx(GYRO_DENSITY**2 * ENBW * bandwidth, rel=0.05)
        assert 0.3 < ours[1] / ours[0] < 0.65  # correlated, between 500 Hz's 0.65 and 0


def test_the_dlpf_is_scipys_butterworth_without_importing_scipy_signal() -> None:
    """The part's filter written out (scipy.signal costs a second of every simulation's
    start-up: test_first_hour's silence check failed by 0.1 s on a cold machine) equals
    scipy.signal.butter + tf2ss to rounding."""
    import subprocess
    import sys

    from scipy.signal import butter, tf2ss

    from upright.sense.dlpf import _butterworth

    for cutoff in (5.0, 21.0, 44.0, 94.0, 184.0, 260.0):
        for ours, theirs in zip(_butterworth(cutoff, 1000.0),
                                tf2ss(*butter(2, cutoff, fs=1000.0)), strict=True):
            np.testing.assert_allclose(ours, np.atleast_2d(theirs), rtol=0, atol=1e-14)
    code = ("import sys, upright.sense.dlpf as d; d.innovations(94.0, 0.005); "
            "print('scipy.signal' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "False"
