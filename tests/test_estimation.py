"""Estimators: Jacobians, the EKF against the linear KF, the seed's acceptance run, consistency
over seeds (NEES, NIS), faults, and bad input."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.stats import chi2

from upright import Push, Robot, StateFeedback, lqr, simulate
from upright.actuate.saturation import ForceNoise
from upright.errors import ParameterError
from upright.estimate.filters import ComplementaryFilter, TiltKalman
from upright.estimate.kalman import (
    ExtendedKalmanFilter,
    KalmanFilter,
    LinearFilterModel,
    RobotFilterModel,
    noise_covariances,
)
from upright.sense.sensors import MPU6050, Axis, Imu, SensorSuite, WheelEncoder
from upright.sim.metrics import metrics

from .conftest import SEED_Q, SEED_R

DEG = math.pi / 180


def ekf_for(robot: Robot, suite: SensorSuite, rate: float = 200.0,
            **kwargs: object) -> ExtendedKalmanFilter:
    Q, R = noise_covariances(suite, robot, rate)
    return ExtendedKalmanFilter(RobotFilterModel(robot, suite), Q, R, channels=suite.channels,
                                **kwargs)  # type: ignore[arg-type]


def acceptance_suite(**faults: object) -> SensorSuite:
    """MPU-6050 (±2 g, ±250 °/s) 10 cm up the body, 1,000-count encoder on a 40 mm wheel."""
    return SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04),
                       **faults)  # type: ignore[arg-type]


def run_with(robot: Robot, estimator_for: object, seed: int = 1, **faults: object):  # type: ignore[no-untyped-def]
    suite = acceptance_suite(**faults)
    design = lqr(robot.linearize(), SEED_Q, SEED_R)
    estimator = estimator_for(suite)  # type: ignore[operator]
    run = simulate(robot, StateFeedback.from_design(design), x0=[0, 0, 0, 0], duration=10.0,
                   rate=200.0, disturbances=[Push(time=2.0, impulse=0.5)], sensors=suite,
                   estimator=estimator, seed=seed)
    return run, estimator, suite


def test_closed_form_jacobian_matches_finite_differences() -> None:
    robot = Robot(base_mass=0.7, body_mass=0.4, com_height=0.2, base_friction=0.3,
                  pivot_friction=0.02)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, u = rng.normal(size=4) * [1, 1, 1, 3], float(rng.normal() * 5)
        A, B = robot.jacobian(x, u)
        h = 1e-6
        J = np.array([(robot.dynamics(x + h * e, u) - robot.dynamics(x - h * e, u)) / (2 * h)
                      for e in np.eye(4)]).T
        np.testing.assert_allclose(A, J, atol=1e-6, rtol=1e-6)
        dB = (robot.dynamics(x, u + h) - robot.dynamics(x, u - h)) / (2 * h)
        np.testing.assert_allclose(B[:, 0], dB, atol=1e-7)
    A0, B0 = robot.jacobian(np.zeros(4), 0.0)
    np.testing.assert_array_equal(A0, robot.linearize().A)
    np.testing.assert_array_equal(B0, robot.linearize().B)


@pytest.mark.parametrize("mount", ["motor", "rail"])
def test_measurement_jacobian_matches_finite_differences(seed_robot: Robot, mount: str) -> None:
    suite = SensorSuite(imu=MPU6050(), encoder=WheelEncoder(mount=mount))  # type: ignore[arg-type]
    model = RobotFilterModel(seed_robot, suite)
    z = np.array([0.1, 0.5, 0.3, -1.5, 0.01, 0.4])
    u, h = 2.0, 1e-6
    Hn = np.array([(model.h(z + h * e, u) - model.h(z - h * e, u)) / (2 * h)
                   for e in np.eye(6)]).T
    np.testing.assert_allclose(model.H(z, u), Hn, atol=1e-6)
    # the process Jacobian is the second-order expansion of e^{A dt}: error O((A dt)³)
    dt = 0.005
    Fn = np.array([(model.f(z + h * e, u, dt) - model.f(z - h * e, u, dt)) / (2 * h)
                   for e in np.eye(6)]).T
    A, _ = seed_robot.jacobian(z[:4], u)
    assert np.abs(model.F(z, u, dt) - Fn).max() < np.abs(A * dt).max() ** 3


def test_ekf_on_the_linear_model_is_the_linear_kalman_filter(seed_robot: Robot) -> None:
    """Same measurements, same forces: the EKF's machinery (prediction, sequential Joseph
    updates, gating that does not fire) on the linear model reproduces the batch KF."""
    design = lqr(seed_robot.linearize(), SEED_Q, SEED_R)
    suite = acceptance_suite()
    model = LinearFilterModel.from_robot(seed_robot, suite, 0.005)
    Q, R = noise_covariances(suite, seed_robot, 200.0)
    kf = KalmanFilter(model, Q, R)
    run = simulate(seed_robot, StateFeedback.from_design(design), x0=[0, 0, 0.05, 0],
                   duration=3.0, rate=200.0, sensors=suite, estimator=kf, seed=4)
    assert not run.fell
    ekf = ExtendedKalmanFilter(model, Q, R, channels=suite.channels, gate=1 - 1e-15)
    ekf.reset(run.x_hat[0])
    replay = [run.x_hat[0]] + [ekf.step(run.y[k], float(run.u_held[k - 1, 0]), 0.005)
                               for k in range(1, run.tk.size)]
    np.testing.assert_allclose(np.array(replay), run.x_hat, atol=1e-9, rtol=0)
    assert ekf.counters.gated == {} and ekf.counters.widened == 0


def test_acceptance_run_ekf_beats_the_hobby_filters(seed_robot: Robot) -> None:
    ekf_run, ekf, _ = run_with(seed_robot, lambda s: ekf_for(seed_robot, s))
    assert not ekf_run.fell and ekf_run.status == "completed"
    m = metrics(ekf_run)
    assert m.settling_time is not None and m.settling_time < 5.0
    ekf_rms = m.estimation_rms[2]  # type: ignore[index]
    assert math.degrees(ekf_rms) <= 0.3
    for other in (lambda s: ComplementaryFilter(s, tau=1.0), TiltKalman):
        other_run, _, _ = run_with(seed_robot, other)
        other_rms = metrics(other_run).estimation_rms[2]  # type: ignore[index]
        assert other_run.fell or ekf_rms <= 0.5 * other_rms
    assert ekf.gyro_bias == pytest.approx(ekf_run.diagnostics["gyro_bias_true"][-1], rel=0.2)
    assert ekf.counters.widened >= 1  # the push was seen as a push


def test_faults_are_survived_and_counted(seed_robot: Robot) -> None:
    faults = {"dropouts": {"gyro": [(3.0, 3.05)]},
              "stuck": {"accel_fwd": [(4.0, 4.1)], "accel_up": [(4.0, 4.1)]},
              "outliers": {"accel_fwd": [(5.0, 60.0)]}}
    run, ekf, _ = run_with(seed_robot, lambda s: ekf_for(seed_robot, s), **faults)
    assert not run.fell
    c = ekf.counters
    assert c.nonfinite["gyro"] == 10  # 50 ms at 200 Hz
    assert c.stuck["accel_fwd"] >= 15 and c.stuck["accel_up"] >= 15
    assert c.gated["accel_fwd"] >= 1
    assert math.degrees(metrics(run).estimation_rms[2]) <= 0.3  # type: ignore[index]
    assert np.all(np.isfinite(run.x_hat))
    assert run.diagnostics["count_nonfinite"][2] == 10


def test_ekf_is_consistent_over_seeds(seed_robot: Robot) -> None:
    """NEES (5 states) and NIS (4 channels), each averaged over 50 seeds at every step, lie in
    their two-sided 95% χ² bands, when the truth is what the filter assumes: white sensor
    noise, a gyro bias (constant + random walk), and white force noise (ForceNoise)."""
    imu = Imu(accel=Axis(400e-6 * 9.80665, lsb=9.80665 / 16384),
              gyro=Axis(0.005 * DEG, bias_sigma=1 * DEG, bias_walk=0.01 * DEG, lsb=DEG / 131),
              height=0.1, bandwidth=94.0)
    design = lqr(seed_robot.linearize(), SEED_Q, SEED_R)
    seeds = 50
    nees, nis = [], []
    for seed in range(seeds):
        suite = SensorSuite(imu=imu, encoder=WheelEncoder(20000, 1.0, 0.04))
        run = simulate(seed_robot, StateFeedback.from_design(design), x0=[0, 0, 0.02, 0],
                       duration=1.5, rate=200.0, sensors=suite, seed=seed,
                       estimator=ekf_for(seed_robot, suite), actuator=ForceNoise(0.3))
        D = run.diagnostics
        e = np.column_stack([D["x_true"] - run.x_hat, D["gyro_bias_true"] - D["z"][:, 4]])[1:]
        P = D["P"][1:, :5, :5]
        nees.append(np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e))
        nis.append(D["nis"][1:])
    for values, dof in ((np.mean(nees, axis=0), 5), (np.mean(nis, axis=0), 4)):
        lo, hi = chi2.ppf([0.025, 0.975], dof * seeds) / seeds
        inside = np.mean((values > lo) & (values < hi))
        assert inside >= 0.85, (dof, inside)
        assert lo < values.mean() < hi


def test_bad_estimator_input(seed_robot: Robot) -> None:
    suite = acceptance_suite()
    Q, R = noise_covariances(suite, seed_robot, 200.0)
    with pytest.raises(ParameterError, match="^Q"):
        ExtendedKalmanFilter(RobotFilterModel(seed_robot, suite), Q[:5, :5], R,
                             channels=suite.channels)
    with pytest.raises(ParameterError, match="^R"):
        ExtendedKalmanFilter(RobotFilterModel(seed_robot, suite), Q, R[:3, :3],
                             channels=suite.channels)
    with pytest.raises(ParameterError, match="^estimator = None"):
        simulate(seed_robot, StateFeedback(np.zeros(4)), x0=[0, 0, 0, 0], duration=1.0,
                 sensors=suite)
    with pytest.raises(ParameterError, match="^x0"):
        from upright import simulate_batch

        simulate_batch(seed_robot, StateFeedback(np.zeros(4)), x0=np.zeros((2, 4)),
                       duration=1.0, sensors=suite, estimator=ekf_for(seed_robot, suite))
    with pytest.raises(ParameterError, match="^rate"):
        noise_covariances(suite, seed_robot, 0.0)


class PythonLoop(StateFeedback):
    """The same law; not the exact type, so the simulator runs its per-tick Python loop."""


@pytest.mark.parametrize("delay", [0, 1])
def test_the_compiled_full_stack_is_the_python_loop(seed_robot: Robot, delay: int) -> None:
    """The same steps, bit for bit, over 6 s with a push: the compiled law sums K x̂ in
    StateFeedback's order (a last-bit difference would be amplified where an encoder count
    or the gate switches: it once grew to 7 cm after 2.8 s)."""
    from upright import Saturation

    design = lqr(seed_robot.linearize(), SEED_Q, SEED_R)
    runs = []
    for law in (StateFeedback, PythonLoop):
        suite = acceptance_suite()
        runs.append(simulate(seed_robot, law(design.K), x0=[0, 0, 0.05, 0], duration=6.0,
                             rate=200.0, sensors=suite, estimator=ekf_for(seed_robot, suite),
                             seed=9, disturbances=[Push(1.0, 0.3)], delay_ticks=delay,
                             actuator=Saturation(5.0)))
    fused, python = runs
    for name in ("x", "u", "x_hat", "u_cmd", "u_held", "y"):
        np.testing.assert_array_equal(getattr(fused, name), getattr(python, name), name)
    for name in ("nis", "z", "P", "innovation", "x_true", "gyro_bias_true"):
        np.testing.assert_array_equal(fused.diagnostics[name], python.diagnostics[name], name)
    np.testing.assert_array_equal(fused.diagnostics["count_gated"],
                                  python.diagnostics["count_gated"])
    assert fused.reason == python.reason


def test_a_non_finite_covariance_is_reported_not_looped_on(seed_robot: Robot) -> None:
    suite = acceptance_suite()
    ekf = ekf_for(seed_robot, suite)
    ekf.reset(np.zeros(4))
    ekf.P[0, 0] = math.nan  # as after a divergence
    x_hat = ekf.step(np.array([0.0, 9.81, 0.0, 0.0]), 0.0, 0.005)
    assert not np.all(np.isfinite(x_hat))  # the simulator then stops and says why
    assert ekf.counters.repaired_covariance == 1


def test_why_tilt_kalman_falls_on_a_balanced_robot() -> None:
    """Noise-free sensors: the accelerometer's angle is θ + ẍ/g − (h/g)·θ̈ (fitted against the
    true accelerations: 1/g and h/g to 10% and 30%), the base accelerates at about −gθ, so that
    angle barely sees the tilt; TiltKalman's bias then runs away and the robot falls, where a
    slow complementary filter, and TiltKalman with its bias frozen, stay up."""
    from upright.estimate.filters import ComplementaryFilter, TiltKalman
    from upright.sense.sensors import Axis, Imu

    robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    K = lqr(robot.linearize(), SEED_Q, SEED_R).K
    height = 0.1
    suite = SensorSuite(imu=Imu(accel=Axis(0.0), gyro=Axis(0.0), height=height, bandwidth=100.0),
                        encoder=WheelEncoder(100000, 1.0, 0.04))

    def run(estimator: Any, duration: float = 10.0) -> Any:
        return simulate(robot, StateFeedback(K), x0=[0, 0, 0.02, 0], duration=duration,
                        sensors=suite, estimator=estimator, seed=1)

    early = run(TiltKalman(suite), 2.5)
    x_true, y = early.diagnostics["x_true"], early.y
    S, h = early.meta["substeps"], 1.0 / 200.0 / early.meta["substeps"]
    xdd = np.gradient(early.x[:, 1], h)[::S][:len(x_true)]
    thdd = np.gradient(early.x[:, 3], h)[::S][:len(x_true)]
    error = np.arctan2(y[:, 0], y[:, 1]) - x_true[:, 2]
    (a, b), *_ = np.linalg.lstsq(np.column_stack([xdd, thdd]), error, rcond=None)
    assert a == pytest.approx(1.0 / 9.81, rel=0.1) and b == pytest.approx(-height / 9.81, rel=0.3)
    ratio = np.median(xdd[50:] / (9.81 * x_true[50:, 2]))
    assert ratio == pytest.approx(-1.0, abs=0.15)  # ẍ ≈ −gθ
    tkj = TiltKalman(suite)
    fell = run(tkj)
    assert fell.fell and 3.0 < fell.fell_at < 8.0 and abs(tkj.bias) > 0.3  # the bias ran away
    assert run(ComplementaryFilter(suite, tau=1.0)).status == "completed"
    assert run(TiltKalman(suite, q_bias=0.0)).status == "completed"


def test_a_singular_innovation_covariance_gives_nan_as_ieee_not_an_exception() -> None:
    """A filter that has diverged (found in a Monte Carlo sample: the gyro clipped while the
    robot fell, the EKF's state reached 1e6) can meet an exactly singular S: the compiled
    solve divides as IEEE 754 and the exported C do, so the estimate is non-finite and the
    run stops with that reason instead of raising ZeroDivisionError."""
    from upright.estimate._kf import solve_in_place

    b = np.ones((2, 1))
    solve_in_place(np.zeros((2, 2)), b)
    assert not np.isfinite(b).all()
    b = np.array([[1.0], [2.0]])
    solve_in_place(np.array([[2.0, 0.0], [0.0, 4.0]]), b)
    assert b[:, 0].tolist() == [0.5, 0.5]


@pytest.mark.parametrize("monitor", ["fixed", "ina219"])
def test_the_init_turning_robots_ekf_while_it_drives_and_what_check_says(
        monitor: str, capsys: pytest.CaptureFixture[str], tmp_path: Any) -> None:
    """Found in issue 24: on the robot `upright init --robot turning` writes — its pack full
    (12.6 V), the mapper believing the nominal 11.1 V, so the motors give 13.5% more torque
    than the estimator is told — the EKF's tilt estimate sits 4.8° wrong driving at 0.4 m/s
    (0.076 m/s in the speed; the linear filters 0.03°). Measured against the hidden truth (the
    simulator's state): with the battery measured the EKF is right (within 0.01°), with the
    belief it is not; and check says so, naming the key and what to do."""
    import tomllib

    from upright.app.cli import main
    from upright.app.template import config_template
    from upright.config import parse_config

    data = tomllib.loads(config_template("turning"))
    data.update(disturbance=[], command=[{"time": 0.3, "speed": 0.4}],
                scenario={**data["scenario"], "duration": 10.0})
    data["hardware"] = {"battery_monitor": monitor}
    config = parse_config(data)
    run = config.run("lqr")
    assert run.status == "completed"
    error = run.x_hat[1000:] - run.diagnostics["x_true"][1000:]  # after 5 s: driving steadily
    tilt, speed = abs(error[:, 2].mean()), abs(error[:, 1].mean())
    if monitor == "ina219":
        assert tilt < math.radians(0.2) and speed < 0.005, (math.degrees(tilt), speed)
    else:  # measured 4.8° and 0.076 m/s: the shortfall the warning names
        assert tilt > math.radians(2.0) and speed > 0.03, (math.degrees(tilt), speed)
    import tomli_w

    path = tmp_path / "turning.toml"
    path.write_text(tomli_w.dumps(data))
    capsys.readouterr()
    assert main(["check", str(path)]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "EKF is told" in line]
    assert len(warned) == (1 if monitor == "fixed" else 0), warned
    if warned:
        assert 'hardware.battery_monitor = "fixed" (battery_voltage = 11.1 V believed)' in (
            warned[0]) and "13.5% more torque" in warned[0] and '"ina219"' in warned[0]
