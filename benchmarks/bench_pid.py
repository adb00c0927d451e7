"""PID at the speed of state feedback (issue 11), measured side by side, interleaved.

1. One PID tick on a scalar: ``upright.PID.update(y, dt)`` against simple-pid's
   ``PID(y, dt=dt)`` (same gains, no sample-time gating), and ``PID.step`` on an x̂ row.
2. A 10 s run of the seed's robot at 200 Hz with 10 substeps: LQR, PID and cascade, each on the
   compiled engine and on the Python reference tick, with ideal sensing and through the
   ``upright init`` stack (MPU-6050 + encoder + EKF). Target: PID and cascade ≤ 2× the LQR run.

    python benchmarks/bench_pid.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time
import timeit
from collections.abc import Callable

import numpy as np
import simple_pid

from upright import (
    MPU6050,
    PID,
    Bounds,
    CascadePID,
    ExtendedKalmanFilter,
    Push,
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

ROBOT = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
K = lqr(ROBOT.linearize(), [1, 1, 10, 1], 1).K
SUITE = SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04))
QN, RN = noise_covariances(SUITE, ROBOT, rate=200.0)
LAWS: dict[str, Callable[[], object]] = {
    "lqr": lambda: StateFeedback(K),
    "pid": lambda: PID(30.0, 20.0, 2.5),
    "cascade": lambda: CascadePID.from_state_feedback(K),
}


def one_run(law: str, engine: str, sensed: bool) -> float:
    kwargs: dict[str, object] = dict(x0=[0, 0, 0.1, 0], duration=10.0, rate=200.0,
                                     actuator=Saturation(5.0), engine=engine,
                                     disturbances=[Push(time=5.0, impulse=0.3)], seed=1)
    if sensed:
        kwargs.update(sensors=SUITE, estimator=ExtendedKalmanFilter(
            RobotFilterModel(ROBOT, SUITE), QN, RN, channels=SUITE.channels))
    start = time.perf_counter()
    simulate(ROBOT, LAWS[law](), **kwargs)  # type: ignore[arg-type]
    return time.perf_counter() - start


def per_call(fn: Callable[[], object], number: int = 20000) -> float:
    return min(timeit.repeat(fn, number=number, repeat=7)) / number


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    ours, theirs = PID(30.0, 20.0, 2.5), simple_pid.PID(30.0, 20.0, 2.5, setpoint=0.0,
                                                    sample_time=None)
    x, free = np.array([[0.0, 0.0, 0.1, 0.0]]), Bounds.unbounded(1)
    t_update = per_call(lambda: ours.update(0.1, 0.005))
    t_simple = per_call(lambda: theirs(0.1, dt=0.005))
    t_step = per_call(lambda: ours.step(x, 0.005, free))
    print("one PID tick on a scalar (best of 7 × 20,000 calls)")
    print(f"  simple-pid PID(y, dt)          {1e6 * t_simple:6.2f} µs")
    print(f"  upright PID.update(y, dt)      {1e6 * t_update:6.2f} µs  "
          f"{t_update / t_simple:4.2f}× simple-pid")
    print(f"  upright PID.step(x̂, dt, bounds) {1e6 * t_step:6.2f} µs  "
          f"{t_step / t_simple:4.2f}× simple-pid")
    cases = [(law, engine, sensed) for sensed in (False, True)
             for engine in ("compiled", "python") for law in LAWS]
    for case in cases:  # warm: numba's cache loaded, nothing compiled in the timing
        one_run(*case)
    times: dict[tuple[str, str, bool], list[float]] = {case: [] for case in cases}
    for _ in range(args.repeats):
        for case in cases:
            times[case].append(one_run(*case))
    print(f"\n10 s at 200 Hz, 10 substeps; median of {args.repeats} [min, max]")
    for sensed in (False, True):
        base = statistics.median(times[("lqr", "compiled", sensed)])
        print(f"  {'MPU-6050 + encoder + EKF' if sensed else 'ideal sensing (the true state)'}")
        for engine in ("compiled", "python"):
            for law in LAWS:
                samples = times[(law, engine, sensed)]
                med = statistics.median(samples)
                print(f"    {law:8s} {engine:9s} {1e3 * med:8.2f} ms  [{1e3 * min(samples):.2f}, "
                      f"{1e3 * max(samples):.2f}]  {med / base:6.2f}× the compiled LQR run")


if __name__ == "__main__":
    main()
