"""The library refuses what would be wrong, naming the argument — and the linear Kalman filter
(the one a microcontroller runs) has the EKF's outlier gate: one 1e6 rad/s gyro sample does not
make the robot fall."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from upright import (
    MPU6050,
    ExtendedKalmanFilter,
    ParameterError,
    Robot,
    RobotFilterModel,
    Saturation,
    SensorSuite,
    StateFeedback,
    WheelEncoder,
    lqr,
    noise_covariances,
    simulate,
)
from upright.estimate._kf import gate
from upright.estimate.filters import ComplementaryFilter
from upright.estimate.kalman import KalmanFilter, LinearFilterModel, SteadyStateKalman
from upright.runtime import Runtime, SimulatedBackend, VirtualClock

ROBOT = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
K = lqr(ROBOT.linearize(), [1, 1, 10, 1], 1).K


def suite(**faults: Any) -> SensorSuite:
    return SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04), **faults)


def kf(sensors: SensorSuite, **options: Any) -> KalmanFilter:
    Q, R = noise_covariances(sensors, ROBOT, rate=200.0)
    return KalmanFilter(LinearFilterModel.from_robot(ROBOT, sensors, 0.005), Q, R, **options)


def run(estimator: Any, sensors: SensorSuite) -> Any:
    return simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0.05, 0], duration=5.0, sensors=sensors,
                    estimator=estimator, seed=3, actuator=Saturation(5.0))


def test_one_wild_gyro_sample_does_not_make_the_robot_fall() -> None:
    wild = suite(outliers={"gyro": [(2.0, 1e6)]})
    gated = run(kf(wild), wild)
    assert gated.status == "completed"
    error = np.abs(gated.x_hat[:, 2] - gated.diagnostics["x_true"][:, 2])
    assert error.max() < np.radians(0.1)
    ungated = run(kf(wild, gate=None), wild)  # the same sample, the filter without its gate
    assert ungated.fell and 2.0 < ungated.fell_at < 3.0


def test_a_missing_sample_is_left_out_even_without_the_gate() -> None:
    gaps = suite(dropouts={"gyro": [(2.0, 2.05)]})
    result = run(kf(gaps, gate=None), gaps)
    assert result.status == "completed" and np.all(np.isfinite(result.x_hat))


def test_leaving_a_channel_out_is_exactly_the_update_without_it() -> None:
    """The gate zeroes channel i's row and column of S (1 on the diagonal), its column of
    P Cᵀ and its innovation: the gain is then the one of the filter without channel i —
    checked against K = P Cₖᵀ (Cₖ P Cₖᵀ + Rₖ)⁻¹ over the kept channels k, by numpy."""
    rng = np.random.default_rng(4)
    A = rng.standard_normal((6, 6))
    P = A @ A.T + np.eye(6)
    C = rng.standard_normal((4, 6))
    R = np.diag([0.1, 0.2, 0.3, 0.4])
    nu = np.array([0.1, 1e6, -0.2, 0.05])  # channel 1 is wild
    PCt = P @ C.T
    S = C @ PCt + R
    rejections = np.zeros(4, dtype=np.int64)
    gate(nu, S, PCt, 15.0, 1, rejections)
    assert rejections.tolist() == [0, 1, 0, 0] and nu[1] == 0.0
    gain = np.linalg.solve(S, PCt.T).T
    kept = [0, 2, 3]
    reduced = P @ C[kept].T @ np.linalg.inv(C[kept] @ P @ C[kept].T + R[np.ix_(kept, kept)])
    np.testing.assert_allclose(gain[:, kept], reduced, rtol=1e-10, atol=1e-12)
    assert np.all(gain[:, 1] == 0.0)
    nu2 = np.array([0.1, 1e6, -0.2, 0.05])  # the same channel wild again: the model is wrong
    S2, PCt2 = C @ (P @ C.T) + R, P @ C.T
    gate(nu2, S2, PCt2, 15.0, 1, rejections)
    assert nu2[1] == 1e6 and rejections.tolist() == [0, 0, 0, 0]  # used this time
    two = np.array([1e3, 1e3, 0.0, 0.0])  # two at once (a push): both used
    gate(two, C @ (P @ C.T) + R, P @ C.T, 15.0, 1, rejections)
    assert two[0] == 1e3 and two[1] == 1e3


def _covariances() -> tuple[SensorSuite, Any, Any]:
    s = suite()
    Q, R = noise_covariances(s, ROBOT, rate=200.0)
    return s, Q, R


@pytest.mark.parametrize(("make", "message"), [
    (lambda s, Q, R: KalmanFilter(LinearFilterModel.from_robot(ROBOT, s, 0.005), Q, -R),
     r"^R = .*: expected a positive definite matrix \(its smallest eigenvalue is -"),
    (lambda s, Q, R: KalmanFilter(LinearFilterModel.from_robot(ROBOT, s, 0.005),
                                  Q + np.triu(np.ones_like(Q), 1) * 1e-3, R),
     "^Q = .*: expected a symmetric matrix"),
    (lambda s, Q, R: KalmanFilter(LinearFilterModel.from_robot(ROBOT, s, 0.005), Q, 0 * R),
     "^R = .*: expected a positive definite matrix"),
    (lambda s, Q, R: SteadyStateKalman(LinearFilterModel.from_robot(ROBOT, s, 0.005), Q, 0 * R),
     "^R = .*: expected a positive definite matrix"),
    (lambda s, Q, R: KalmanFilter(LinearFilterModel.from_robot(ROBOT, s, 0.005), Q, R,
                                  gate=1.5), r"^gate = 1.5: expected a probability in \(0, 1\)"),
    (lambda s, Q, R: ExtendedKalmanFilter(RobotFilterModel(ROBOT, s), -Q, R,
                                          channels=s.channels),
     "^Q = .*: expected a positive semidefinite matrix"),
    (lambda s, Q, R: ExtendedKalmanFilter(RobotFilterModel(ROBOT, s), Q, -R,
                                          channels=s.channels),
     "^R = .*: expected a positive definite matrix"),
    (lambda s, Q, R: simulate(ROBOT, StateFeedback([1, 2, 3]), x0=[0, 0, 0.1, 0], duration=1.0),
     r"^K = 'a gain of shape \(1, 3\)': expected shape \(1, 4\)"),
    (lambda s, Q, R: simulate(ROBOT, StateFeedback(np.ones((2, 4))), x0=[0, 0, 0.1, 0],
                              duration=1.0), r"^K = 'a gain of shape \(2, 4\)'"),
    (lambda s, Q, R: simulate(ROBOT, StateFeedback(K), x0=[0, 0, float("nan"), 0],
                              duration=1.0), "^x0 = .*: expected finite numbers"),
    (lambda s, Q, R: lqr(ROBOT.linearize(), [1, 1, 10, 1], 0),
     "^R = 0: expected a positive definite matrix"),
])
def test_the_library_refuses_what_would_be_wrong_naming_the_argument(make: Any,
                                                                     message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        make(*_covariances())


IMU_ONLY = SensorSuite(imu=MPU6050(height=0.1))


FULL = suite()


@pytest.mark.parametrize("make", [
    lambda: ExtendedKalmanFilter(RobotFilterModel(ROBOT, FULL),
                                 *noise_covariances(FULL, ROBOT, rate=200.0),
                                 channels=FULL.channels),
    lambda: kf(FULL),
    lambda: SteadyStateKalman(LinearFilterModel.from_robot(ROBOT, FULL, 0.005),
                              *noise_covariances(FULL, ROBOT, rate=200.0)),
    lambda: ComplementaryFilter(FULL),
], ids=["ekf", "kalman", "steady-kalman", "complementary"])
@pytest.mark.parametrize("where", ["python", "compiled", "runtime"])
def test_an_estimator_for_other_sensors_is_refused_before_the_run(make: Any, where: str) -> None:
    # an estimator made for the IMU and the encoder, given the IMU alone: before, the Kalman
    # filter's compiled update read past the end of y (the process aborted in free()), the EKF
    # failed at the first tick naming y, the tilt filter read a fourth value that was not there
    pattern = r"^estimator = '\w+': expected an estimator for the sensors' "
    with pytest.raises(ParameterError, match=pattern + r"channels \('accel_fwd', 'accel_up', "
                       r"'gyro'\), not \('accel_fwd', 'accel_up', 'gyro', 'encoder'\)"):
        if where == "runtime":
            backend = SimulatedBackend(ROBOT, IMU_ONLY, x0=[0, 0, 0.05, 0], rate=200.0,
                                       duration=1.0)
            Runtime(backend, make(), StateFeedback(K), rate=200.0, clock=VirtualClock())
        else:
            simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0.05, 0], duration=1.0,
                     sensors=IMU_ONLY, estimator=make(), engine=where,
                     actuator=Saturation(5.0))


def test_a_steady_kalman_gain_that_does_not_exist_is_refused_naming_the_model() -> None:
    # an IMU alone cannot see the base's position: the Riccati equation has no stabilising
    # solution (before: scipy's LinAlgError reached the user)
    with pytest.raises(ParameterError, match=r"^model = .*: expected a model whose states the "
                       r"channels \('accel_fwd', 'accel_up', 'gyro'\) observe"):
        SteadyStateKalman(LinearFilterModel.from_robot(ROBOT, IMU_ONLY, 0.005),
                          *noise_covariances(IMU_ONLY, ROBOT, rate=200.0))


@pytest.mark.parametrize("n", [3, 5])
def test_a_kalman_filter_refuses_a_measurement_of_another_length(n: int) -> None:
    f = kf(suite())
    with pytest.raises(ParameterError, match=rf"^y = 'shape \({n},\)': expected 4 values, one "
                       r"per channel \('accel_fwd', 'accel_up', 'gyro', 'encoder'\)"):
        f.step(np.zeros(n), 0.0, 0.005)
    assert np.all(np.isfinite(f.P))  # nothing was read or written past the end


@pytest.mark.parametrize(("call", "says"), [
    ("seed", r"^seed = -1: expected an integer >= 0, or None$"),
    ("seed_float", r"^seed = 1\.5: expected an integer >= 0, or None$"),
    ("robot", r"^com_height = 1e\+300: expected a real robot's SI value, at most 1e\+100$"),
    ("script", r"^rows = 'abc': expected rows of \(time, speed, yaw_rate\)$"),
    ("wilson", r"^successes = -1: expected an integer >= 0$"),
    ("wilson_n", r"^successes = 3: expected at most n = 0$"),
])
def test_the_newer_apis_name_the_argument(call: str, says: str) -> None:
    """Regression: these raised numpy's or Python's own errors (a TypeError from SeedSequence,
    an OverflowError from the default inertia, a float conversion, a math domain error)."""
    from upright import Robot, StateFeedback, simulate
    from upright.errors import ParameterError
    from upright.presets import SEED
    from upright.robust.monte_carlo import wilson
    from upright.runtime.commands import ScriptCommands

    calls = {
        "seed": lambda: simulate(SEED, StateFeedback([[0, 0, 30, 3]]), x0=[0, 0, 0.1, 0],
                                 duration=0.1, seed=-1),
        "seed_float": lambda: simulate(SEED, StateFeedback([[0, 0, 30, 3]]),
                                       x0=[0, 0, 0.1, 0], duration=0.1, seed=1.5),
        "robot": lambda: Robot(base_mass=0.5, body_mass=0.5, com_height=1e300),
        "script": lambda: ScriptCommands("abc"),  # type: ignore[arg-type]
        "wilson": lambda: wilson(-1, 5),
        "wilson_n": lambda: wilson(3, 0),
    }
    with pytest.raises(ParameterError, match=says):
        calls[call]()
