"""The seed's noise lesson: where the PID's derivative comes from decides whether it balances.

    python examples/noise_lesson.py [OUTDIR]

The same PD on the seed's robot, its angle from a complementary filter, its D term computed
four ways from an MPU-6050 and a wheel encoder: by differencing the raw accelerometer angle,
by differencing it through a low-pass, from the gyro, and from the EKF (angle and rate).
Printed: the RMS of the D term and of the force, the tilt error, and whether it stayed up.
"""

import math
import sys
from pathlib import Path

import numpy as np

from upright import PID, Push, Robot, Saturation, simulate
from upright.estimate.filters import ComplementaryFilter
from upright.estimate.kalman import ExtendedKalmanFilter, RobotFilterModel, noise_covariances
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder


class Recording(PID):
    """A PID that keeps its D term for the printout."""

    def reset(self, output: float | None = None) -> None:
        super().reset(output)
        self.d_terms: list[float] = []

    def step(self, x_hat, dt, bounds):  # type: ignore[no-untyped-def]
        u = super().step(x_hat, dt, bounds)
        self.d_terms.append(float(np.squeeze(self.last_terms["D"])))
        return u


class DifferencedAngle(ComplementaryFilter):
    """The complementary filter's angle, but the rate from differencing the raw accelerometer
    angle atan2(a_fwd, a_up), low-passed with time constant ``T_f`` (0: none)."""

    def __init__(self, suite: SensorSuite, T_f: float) -> None:
        super().__init__(suite, tau=1.0)
        self.T_f = T_f

    def reset(self, x0):  # type: ignore[no-untyped-def]
        super().reset(x0)
        self.previous, self.derivative = float(x0[2]), 0.0

    def step(self, y, u, dt):  # type: ignore[no-untyped-def]
        x_hat = super().step(y, u, dt)
        raw = math.atan2(y[0], y[1])
        alpha = self.T_f / (self.T_f + dt)
        self.derivative = alpha * self.derivative + (1 - alpha) * (raw - self.previous) / dt
        self.previous = raw
        x_hat[3] = self.derivative
        return x_hat


robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
cases = {
    "raw angle, differenced": lambda s: DifferencedAngle(s, 0.0),
    "raw angle, low-passed (T_f = 20 ms)": lambda s: DifferencedAngle(s, 0.02),
    "gyro rate": lambda s: ComplementaryFilter(s, tau=1.0),
    "EKF rate": "ekf",
}
runs = {}
print(f"{'derivative from':36s} | RMS D (N) | RMS F (N) | RMS θ error (deg) | balanced")
for name, make in cases.items():
    suite = SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04))
    if make == "ekf":
        Q, R = noise_covariances(suite, robot, 200.0)
        estimator = ExtendedKalmanFilter(RobotFilterModel(robot, suite), Q, R,
                                         channels=suite.channels)
    else:
        estimator = make(suite)  # type: ignore[operator]
    pid = Recording(30.0, 0.0, 2.5, derivative="measured")
    run = simulate(robot, pid, x0=[0, 0, 0.05, 0], duration=5.0, rate=200.0, sensors=suite,
                   estimator=estimator, actuator=Saturation(5.0), seed=2,
                   disturbances=[Push(time=2.0, impulse=0.1)], label=name)
    runs[name] = run
    error = run.x_hat[:, 2] - run.diagnostics["x_true"][:, 2]
    d_rms = math.sqrt(np.mean(np.square(pid.d_terms)))
    f_rms = math.sqrt(np.mean(run.u_held[:, 0] ** 2))
    print(f"{name:36s} | {d_rms:9.3f} | {f_rms:9.3f} | "
          f"{math.degrees(math.sqrt(np.mean(error**2))):17.3f} | {'yes' if not run.fell else 'no'}")

raw = runs["raw angle, differenced"]
ekf = runs["EKF rate"]
assert not ekf.fell
assert raw.fell or np.mean(raw.u_held[:, 0] ** 2) > 4 * np.mean(ekf.u_held[:, 0] ** 2)

if len(sys.argv) > 1:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9, 4))
    measured = np.degrees(np.arctan2(ekf.y[:, 0], ekf.y[:, 1]))
    ax.plot(ekf.tk, measured, ".", markersize=2, color="grey", label="measured: atan2(a_fwd, a_up)")
    ax.plot(ekf.tk, np.degrees(ekf.diagnostics["x_true"][:, 2]), label="true θ", linewidth=2)
    ax.plot(ekf.tk, np.degrees(ekf.x_hat[:, 2]), "--", label="EKF estimate")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tilt (deg)")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title("True, measured and estimated tilt (the push at 2 s fools the accelerometer)")
    fig.tight_layout()
    path = out / "noise_lesson.png"
    fig.savefig(path, dpi=110)
    print("wrote", path)
