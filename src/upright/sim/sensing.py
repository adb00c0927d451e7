"""The loop's first two stages, sense → estimate, for the simulator.

The sensors are sampled at t_k (:class:`~upright.sense.sampler.SensorSampler`). The estimator
starts at x0 at t_0 (x̂_0 = x0); from t_1 on it predicts over each period with the force the
controller believes was applied over it and updates with y_k. A non-finite estimate is never
passed to the controller: the run stops and says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.errors import ParameterError
from upright.estimate.filters import PassThrough
from upright.interfaces import Plant
from upright.plants.disturbances import Disturbance
from upright.sense.sampler import SensorSampler
from upright.sense.sensors import SensorSuite

__all__ = ["SenseEstimate"]


class SenseEstimate:
    """Samples the sensors and runs the estimator, keeping what both produced."""

    def __init__(self, robot: Plant, sensors: SensorSuite | None, estimator: Any,
                 disturbances: Sequence[Disturbance], rate: float, N: int,
                 rng: np.random.Generator, actuator: Any = None) -> None:
        if sensors is None:
            raise ParameterError("sensors", None, "a SensorSuite when an estimator is given")
        if not isinstance(sensors, SensorSuite):
            raise ParameterError("sensors", sensors, "a SensorSuite")
        sensors.check_rate(rate)
        if estimator is None:
            if sensors.full_state is None:
                raise ParameterError("estimator", None, "an estimator for IMU and encoder "
                                     "measurements (e.g. ExtendedKalmanFilter)")
            estimator = PassThrough()
        if not (hasattr(estimator, "reset") and hasattr(estimator, "step")):
            raise ParameterError("estimator", estimator, "an Estimator (reset(x0), step())")
        self.robot, self.sensors, self.estimator = robot, sensors, estimator
        self.sampler = SensorSampler(robot, sensors, disturbances, rng, actuator)
        self.channels = sensors.channels
        self.y = np.full((N, len(self.channels)), np.nan)
        self.x_true = np.full((N, 4), np.nan)
        self.bias_true = np.full(N, np.nan)
        self.N = N
        self.diagnostics: dict[str, FloatArray] = {}
        self._has_diagnostics = hasattr(estimator, "diagnostics")
        self._has_imu = sensors.imu is not None

    def reset(self, x0: FloatArray) -> None:
        """Draw the sensors' per-run errors and start the estimator at x0."""
        self.sampler.reset()
        self.estimator.reset(x0.copy())

    def __call__(self, k: int, t: float, x: FloatArray, u_prev: float, u_known: float,
                 dt: float) -> tuple[FloatArray, str | None]:
        """(x̂_k, None), or (the last estimate, a reason to stop).

        ``u_prev`` is the force that acted on the plant over the last period (for the true
        accelerations); ``u_known`` what the controller knows of it (its command, limited to
        the actuator's bounds), which is all the estimator is told."""
        y = self.sampler.sample(t, x, u_prev, dt)
        self.y[k] = y
        self.x_true[k] = x
        if self._has_imu:
            self.bias_true[k] = self.sensors.gyro_bias
        if k == 0:
            x_hat = x.copy()
        else:
            x_hat = np.asarray(self.estimator.step(y, u_known, dt), dtype=np.float64)
        if x_hat.shape != (4,):
            raise ParameterError("estimator.step()", x_hat.shape,
                                 "an estimate of shape (4,): [x, x_dot, theta, theta_dot]")
        if self._has_diagnostics:
            for name, value in self.estimator.diagnostics().items():
                record = self.diagnostics.get(name)
                if record is None:
                    record = self.diagnostics[name] = np.full((self.N, *np.shape(value)), np.nan)
                record[k] = value
        if not (math.isfinite(x_hat[0]) and math.isfinite(x_hat[1]) and math.isfinite(x_hat[2])
                and math.isfinite(x_hat[3])):
            return x_hat, (f"the estimator produced a non-finite estimate at t = {t:.6g} s; "
                           "it was not passed to the controller, and the run stopped there")
        return x_hat, None

    def records(self, ticks: int) -> tuple[FloatArray, dict[str, FloatArray]]:
        """The measurements and the estimator's diagnostics of the ticks run."""
        diag = {name: values[:ticks] for name, values in self.diagnostics.items()}
        if "P" in diag:
            diag["P_diag"] = np.diagonal(diag["P"], axis1=1, axis2=2).copy()
        diag["x_true"] = self.x_true[:ticks]  # the state the sensors saw at each t_k
        diag["gyro_bias_true"] = self.bias_true[:ticks]
        if hasattr(self.estimator, "counters"):
            counters = self.estimator.counters
            for name in ("nonfinite", "gated", "stuck"):
                table = getattr(counters, name)
                diag[f"count_{name}"] = np.array([table.get(c, 0) for c in self.channels])
            diag["count_repaired_covariance"] = np.array([counters.repaired_covariance])
        return self.y[:ticks], diag
