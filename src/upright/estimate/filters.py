"""Estimators: from the sensors' measurements to the state the controller sees.

Every estimator follows one protocol: ``reset(x0)`` and ``step(y, u, dt) -> x̂`` with y the
measurement vector of a :class:`~upright.sense.sensors.SensorSuite` (its ``channels``;
nan = missing)
and u the force applied over the last period. The output is always ``[x, ẋ, θ, θ̇]``.

- :class:`PassThrough`: y is the state (FullState sensors).
- :class:`RawTilt`: θ = atan2(a_fwd, a_up) and θ̇ = the gyro, unfiltered.
- :class:`ComplementaryFilter`: θ = α(θ + ω dt) + (1 − α) atan2(a_fwd, a_up), α = τ/(τ + dt).
- :class:`TiltKalman`: the two-state angle + gyro-bias filter of balancing-robot firmware.
- :class:`KalmanFilter`: linear, on the zero-order-hold model, state [x, ẋ, θ, θ̇, b_g].
- :class:`ExtendedKalmanFilter`: the same state, the robot's nonlinear dynamics with the applied
  force as process model, the nonlinear accelerometer, gyro and encoder as measurement model.

The three hobby filters take x from the encoder (x = r·(φ − θ̂) on a motor, x itself on a rail)
and ẋ from differencing it, low-passed with ``velocity_filter`` seconds, as firmware does.
"""

from __future__ import annotations

import math

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.errors import ParameterError
from upright.sense.sensors import SensorSuite

__all__ = ["ComplementaryFilter", "PassThrough", "RawTilt", "TiltKalman"]


class PassThrough:
    """x̂ = y: for FullState sensors."""

    def reset(self, x0: FloatArray) -> None:
        """Nothing to reset."""

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """The measurement itself (a missing entry keeps the previous value)."""
        return np.asarray(y, dtype=np.float64)


class _EncoderPosition:
    """x and ẋ from the encoder, as the hobby filters do it."""

    def __init__(self, suite: SensorSuite, velocity_filter: float) -> None:
        if suite.imu is None:
            raise ParameterError("sensors", suite, "an IMU for a tilt filter")
        self.suite = suite
        self.velocity_filter = nonnegative("velocity_filter", velocity_filter, "s")
        self.x = 0.0
        self.v = 0.0

    def reset(self, x0: FloatArray) -> None:
        self.x, self.v = float(x0[0]), float(x0[1])

    def update(self, y: FloatArray, theta: float, dt: float) -> tuple[float, float]:
        enc = self.suite.encoder
        if enc is None or not math.isfinite(y[3]):
            return self.x, self.v  # no encoder: position unknown (held)
        x = y[3] if enc.mount == "rail" else enc.wheel_radius * (y[3] - theta)
        alpha = self.velocity_filter / (self.velocity_filter + dt)
        self.v = alpha * self.v + (1.0 - alpha) * (x - self.x) / dt
        self.x = float(x)
        return self.x, self.v


class _TiltFilter:
    """What the hobby tilt filters share: a tilt, a rate, and the encoder's position."""

    def __init__(self, suite: SensorSuite, velocity_filter: float) -> None:
        self._position = _EncoderPosition(suite, velocity_filter)
        self.theta = 0.0
        self.rate = 0.0

    def reset(self, x0: FloatArray) -> None:
        """Start from x0."""
        self.theta, self.rate = float(x0[2]), float(x0[3])
        self._position.reset(x0)


class RawTilt(_TiltFilter):
    """No filter at all: θ = atan2(a_fwd, a_up) each tick, θ̇ = the gyro (the naive firmware,
    and the seed's noise lesson: differentiate this θ and the D term is mostly noise)."""

    def __init__(self, suite: SensorSuite, velocity_filter: float = 0.02) -> None:
        super().__init__(suite, velocity_filter)

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """The accelerometer's angle and the gyro's rate, as they are."""
        if math.isfinite(y[0]) and math.isfinite(y[1]):
            self.theta = math.atan2(y[0], y[1])
        if math.isfinite(y[2]):
            self.rate = float(y[2])
        x, v = self._position.update(y, self.theta, dt)
        return np.array([x, v, self.theta, self.rate])


class ComplementaryFilter(_TiltFilter):
    """The tilt filter most hobby robots run: the gyro integrated, pulled towards the
    accelerometer's atan2 with time constant ``tau`` (s); α = τ/(τ + dt).

    The accelerometer angle assumes the IMU feels only gravity; on a balancing robot it also
    feels the base's acceleration, which is what biases this filter during pushes.
    """

    def __init__(self, suite: SensorSuite, tau: float = 1.0, velocity_filter: float = 0.02):
        self.tau = positive("tau", tau, "s")
        super().__init__(suite, velocity_filter)

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """One tick."""
        gyro = y[2] if math.isfinite(y[2]) else self.rate
        predicted = self.theta + gyro * dt
        if math.isfinite(y[0]) and math.isfinite(y[1]):
            alpha = self.tau / (self.tau + dt)
            self.theta = alpha * predicted + (1.0 - alpha) * math.atan2(y[0], y[1])
        else:
            self.theta = predicted
        self.rate = float(gyro)
        x, v = self._position.update(y, self.theta, dt)
        return np.array([x, v, self.theta, self.rate])


class TiltKalman:
    """The two-state (angle, gyro bias) Kalman filter of TKJ Electronics' library, used by many
    balancing robots (e.g. the Elegoo Tumbller).

    Predict: θ += dt(ω − b); P = FPFᵀ + Q dt with F = [[1, −dt], [0, 1]]; update with H = [1, 0]
    from the accelerometer angle atan2(a_fwd, a_up). Defaults are the library's Q_angle = 0.001,
    Q_bias = 0.003, R_measure = 0.03, which it applies to angles in degrees: here converted to
    radians (× (π/180)²).
    """

    def __init__(self, suite: SensorSuite, q_angle: float = 0.001 * (math.pi / 180) ** 2,
                 q_bias: float = 0.003 * (math.pi / 180) ** 2,
                 r_measure: float = 0.03 * (math.pi / 180) ** 2, velocity_filter: float = 0.02):
        self.q_angle = nonnegative("q_angle", q_angle, "rad^2/s")
        self.q_bias = nonnegative("q_bias", q_bias, "rad^2/s^3")
        self.r_measure = positive("r_measure", r_measure, "rad^2")
        self._position = _EncoderPosition(suite, velocity_filter)
        self.reset(np.zeros(4))

    def reset(self, x0: FloatArray) -> None:
        """Start from x0 with zero bias and the library's initial P = 0."""
        self.angle, self.bias, self.rate = float(x0[2]), 0.0, float(x0[3])
        self.P = np.zeros((2, 2))
        self._position.reset(x0)

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """One tick (the library's getAngle)."""
        gyro = y[2] if math.isfinite(y[2]) else self.rate + self.bias
        self.rate = float(gyro) - self.bias
        self.angle += dt * self.rate
        P = self.P
        P[0, 0] += dt * (dt * P[1, 1] - P[0, 1] - P[1, 0] + self.q_angle)
        P[0, 1] -= dt * P[1, 1]
        P[1, 0] -= dt * P[1, 1]
        P[1, 1] += self.q_bias * dt
        if math.isfinite(y[0]) and math.isfinite(y[1]):
            S = P[0, 0] + self.r_measure
            K0, K1 = P[0, 0] / S, P[1, 0] / S
            innovation = math.atan2(y[0], y[1]) - self.angle
            self.angle += K0 * innovation
            self.bias += K1 * innovation
            P00, P01 = P[0, 0], P[0, 1]
            P[0, 0] -= K0 * P00
            P[0, 1] -= K0 * P01
            P[1, 0] -= K1 * P00
            P[1, 1] -= K1 * P01
        x, v = self._position.update(y, self.angle, dt)
        return np.array([x, v, self.angle, self.rate])


