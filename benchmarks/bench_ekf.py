"""The cost of sensing and estimation: one EKF + LQR control step, and a 10 s full-stack run.

Full stack: the seed's robot, MPU-6050 + 1,000-count encoder, EKF, LQR, 200 Hz, a 0.5 N·s push,
10 substeps. Against it, side by side: the same run with ideal sensors (the true state), through
the compiled state-feedback loop and through the Python loop. Target: the full stack at least
200× faster than real time.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from upright import Push, Robot, StateFeedback, lqr, simulate
from upright.estimate.kalman import ExtendedKalmanFilter, RobotFilterModel, noise_covariances
from upright.interfaces import Bounds
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder

ROBOT = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
DESIGN = lqr(ROBOT.linearize(), [1, 1, 10, 1], 1)
KW = {"x0": [0, 0, 0, 0], "duration": 10.0, "rate": 200.0,
      "disturbances": [Push(time=2.0, impulse=0.5)]}


class PythonLoop(StateFeedback):
    """Same law; not the exact type, so simulate() runs its per-tick Python loop."""


def make_ekf() -> tuple[SensorSuite, ExtendedKalmanFilter]:
    suite = SensorSuite(imu=MPU6050(), encoder=WheelEncoder(1000, 1.0, 0.04))
    Q, R = noise_covariances(suite, ROBOT, 200.0)
    return suite, ExtendedKalmanFilter(RobotFilterModel(ROBOT, suite), Q, R,
                                       channels=suite.channels)


def full_stack() -> object:
    suite, ekf = make_ekf()
    return simulate(ROBOT, StateFeedback.from_design(DESIGN), sensors=suite, estimator=ekf,
                    seed=1, **KW)


def full_stack_python_loop() -> object:
    suite, ekf = make_ekf()
    return simulate(ROBOT, PythonLoop(DESIGN.K), sensors=suite, estimator=ekf, seed=1, **KW)


def step_costs(n: int = 20000) -> tuple[float, float]:
    _, ekf = make_ekf()
    ekf.reset(np.zeros(4))
    ctrl = StateFeedback.from_design(DESIGN)
    free = Bounds.unbounded(1)
    y = np.array([0.0, 9.81, 0.0, 0.0])
    start = time.perf_counter()
    for _ in range(n):
        ekf.step(y, 0.0, 0.005)
    ekf_only = (time.perf_counter() - start) / n
    start = time.perf_counter()
    for _ in range(n):
        ctrl.step(ekf.step(y, 0.0, 0.005)[np.newaxis], 0.005, free)
    return ekf_only, (time.perf_counter() - start) / n


def main(repeats: int = 9) -> None:
    contenders = {
        "full stack (IMU + encoder + EKF + LQR)": full_stack,
        "full stack through the Python loop": full_stack_python_loop,
        "ideal sensors, compiled loop": lambda: simulate(
            ROBOT, StateFeedback.from_design(DESIGN), **KW),
        "ideal sensors, Python loop": lambda: simulate(ROBOT, PythonLoop(DESIGN.K), **KW),
    }
    for run in contenders.values():
        run()  # compile
    times: dict[str, list[float]] = {name: [] for name in contenders}
    for _ in range(repeats):
        for name, run in contenders.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    ekf_only, ekf_lqr = step_costs()
    print(f"one EKF step: {1e6 * ekf_only:.1f} µs; EKF + LQR step: {1e6 * ekf_lqr:.1f} µs")
    print(f"10 s at 200 Hz, 10 substeps; median of {repeats} [min, max], interleaved")
    for name, samples in times.items():
        med = statistics.median(samples)
        print(f"  {name:40s} {1e3 * med:8.1f} ms [{1e3 * min(samples):.1f}, "
              f"{1e3 * max(samples):.1f}]  {10.0 / med:7.0f}× real time")


if __name__ == "__main__":
    main()
