"""Estimators: from the sensors' measurements to the state the controller sees.

Every estimator follows one protocol: ``reset(x0)`` and ``step(y, u, dt) -> x̂`` with y the
measurement vector of a :class:`~upright.sense.sensors.SensorSuite` (its ``channels``;
nan = missing)
and u the force applied over the last period. The output is always ``[x, ẋ, θ, θ̇]``.

- :class:`PassThrough`: y is the state (FullState sensors).
- :class:`RawTilt`: θ = atan2(a_fwd, a_up) and θ̇ = the gyro, unfiltered.
- :class:`ComplementaryFilter`: θ = α(θ + ω dt) + (1 − α) atan2(a_fwd, a_up), α = τ/(τ + dt).
- :class:`TiltKalman`: the two-state angle + gyro-bias filter of balancing-robot firmware.

The model-based filters are in :mod:`upright.estimate.kalman`: the
:class:`~upright.estimate.kalman.KalmanFilter` (linear, on the zero-order-hold model), its
:class:`~upright.estimate.kalman.SteadyStateKalman` and the
:class:`~upright.estimate.kalman.ExtendedKalmanFilter` (the robot's nonlinear dynamics under
the applied force, the nonlinear accelerometer, gyro and encoder), all on the six states
[x, ẋ, θ, θ̇, b_g, d] (the gyro's bias and a disturbance).

The three hobby filters take x from the encoder (x = r·(φ − θ̂) on a motor, x itself on a rail)
and ẋ from differencing it, low-passed with ``velocity_filter`` seconds, as firmware does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.errors import ParameterError
from upright.sense.sensors import SensorSuite

__all__ = ["COMPLEMENTARY", "RAW", "TILT_KALMAN", "TILT_PARAMS", "TILT_STATE",
           "ComplementaryFilter", "PassThrough", "RawTilt", "TiltKalman", "tilt_update"]


class PassThrough:
    """x̂ = y: for FullState sensors."""

    def reset(self, x0: FloatArray) -> None:
        """Nothing to reset."""

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """The measurement itself (a missing entry keeps the previous value)."""
        return np.asarray(y, dtype=np.float64)


# -- the hobby filters' arithmetic, once: plain float code that Python runs as it is and the
# compiled engine compiles ------------------------------------------------------------------
RAW, COMPLEMENTARY, TILT_KALMAN = 0.0, 1.0, 2.0
TILT_PARAMS = 8
"""fp = [kind (RAW, COMPLEMENTARY, TILT_KALMAN), τ, Q_angle, Q_bias, R_measure, velocity filter
time, encoder kind (0 none, 1 motor, 2 rail), wheel radius]."""
TILT_STATE = 9
"""fs = [x, ẋ, θ, θ̇, gyro bias, P00, P01, P10, P11]: the estimate is fs[:4]."""


def tilt_update(fp: Any, fs: Any, a_fwd: float, a_up: float, gyro: float, encoder: float,
                dt: float) -> None:
    """One tick of a hobby tilt filter on floats (:class:`RawTilt`, :class:`ComplementaryFilter`,
    :class:`TiltKalman`), then x and ẋ from the encoder (held without a reading)."""
    kind = fp[0]
    accel = math.isfinite(a_fwd) and math.isfinite(a_up)
    if kind == RAW:
        if accel:
            fs[2] = math.atan2(a_fwd, a_up)
        if math.isfinite(gyro):
            fs[3] = gyro
    elif kind == COMPLEMENTARY:
        rate = gyro if math.isfinite(gyro) else fs[3]
        predicted = fs[2] + rate * dt
        if accel:
            alpha = fp[1] / (fp[1] + dt)
            fs[2] = alpha * predicted + (1.0 - alpha) * math.atan2(a_fwd, a_up)
        else:
            fs[2] = predicted
        fs[3] = rate
    else:  # TKJ Electronics' getAngle
        rate = gyro if math.isfinite(gyro) else fs[3] + fs[4]
        fs[3] = rate - fs[4]
        fs[2] += dt * fs[3]
        P00, P01, P10, P11 = fs[5], fs[6], fs[7], fs[8]
        P00 += dt * (dt * P11 - P01 - P10 + fp[2])
        P01 -= dt * P11
        P10 -= dt * P11
        P11 += fp[3] * dt
        if accel:
            S = P00 + fp[4]
            K0, K1 = P00 / S, P10 / S
            innovation = math.atan2(a_fwd, a_up) - fs[2]
            fs[2] += K0 * innovation
            fs[4] += K1 * innovation
            P00_, P01_ = P00, P01
            P00 -= K0 * P00_
            P01 -= K0 * P01_
            P10 -= K1 * P00_
            P11 -= K1 * P01_
        fs[5], fs[6], fs[7], fs[8] = P00, P01, P10, P11
    if fp[6] != 0.0 and math.isfinite(encoder):  # x from the wheel's angle relative to the body
        x = encoder if fp[6] == 2.0 else fp[7] * (encoder - fs[2])
        alpha = fp[5] / (fp[5] + dt)
        fs[1] = alpha * fs[1] + (1.0 - alpha) * (x - fs[0]) / dt
        fs[0] = x


class _TiltFilter:
    """What the hobby tilt filters share: their parameters, a tilt, a rate, the encoder's
    position (:func:`tilt_update`)."""

    kind = RAW

    def __init__(self, suite: SensorSuite, velocity_filter: float) -> None:
        if suite.imu is None:
            raise ParameterError("sensors", suite, "an IMU for a tilt filter")
        self.suite = suite
        self.velocity_filter = nonnegative("velocity_filter", velocity_filter, "s")
        self.reset(np.zeros(4))

    def params(self) -> list[float]:
        """fp of :func:`tilt_update`."""
        enc = self.suite.encoder
        kind = 0.0 if enc is None else (2.0 if enc.mount == "rail" else 1.0)
        return [self.kind, *self._gains(), self.velocity_filter, kind,
                1.0 if enc is None else enc.wheel_radius]

    def _gains(self) -> tuple[float, float, float, float]:
        return (1.0, 0.0, 0.0, 1.0)

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels the filter reads, in the order y holds them: its suite's."""
        return self.suite.channels

    def reset(self, x0: FloatArray) -> None:
        """Start from x0 (zero bias, zero covariance)."""
        self._fp = self.params()
        self.fs = [float(x0[0]), float(x0[1]), float(x0[2]), float(x0[3]), 0.0, 0.0, 0.0, 0.0,
                   0.0]

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """One tick: [x, ẋ, θ, θ̇]."""
        fs = self.fs
        tilt_update(self._fp, fs, float(y[0]), float(y[1]), float(y[2]),
                    float(y[3]) if len(y) > 3 else math.nan, dt)
        return np.array(fs[:4])

    @property
    def theta(self) -> float:
        """The tilt estimate (rad)."""
        return self.fs[2]

    @property
    def rate(self) -> float:
        """The tilt-rate estimate (rad/s)."""
        return self.fs[3]


class RawTilt(_TiltFilter):
    """No filter at all: θ = atan2(a_fwd, a_up) each tick, θ̇ = the gyro (the naive firmware,
    and the seed's noise lesson: differentiate this θ and the D term is mostly noise)."""

    kind = RAW

    def __init__(self, suite: SensorSuite, velocity_filter: float = 0.02) -> None:
        super().__init__(suite, velocity_filter)


class ComplementaryFilter(_TiltFilter):
    """The tilt filter most hobby robots run: the gyro integrated, pulled towards the
    accelerometer's atan2 with time constant ``tau`` (s); α = τ/(τ + dt).

    The accelerometer angle assumes the IMU feels only gravity; on a balancing robot it also
    feels the base's acceleration, which is what biases this filter during pushes.
    """

    kind = COMPLEMENTARY

    def __init__(self, suite: SensorSuite, tau: float = 1.0, velocity_filter: float = 0.02):
        self.tau = positive("tau", tau, "s")
        super().__init__(suite, velocity_filter)

    def _gains(self) -> tuple[float, float, float, float]:
        return (self.tau, 0.0, 0.0, 1.0)


class TiltKalman(_TiltFilter):
    """The two-state (angle, gyro bias) Kalman filter of TKJ Electronics' library, used by many
    balancing robots (e.g. the Elegoo Tumbller).

    Predict: θ += dt(ω − b); P = FPFᵀ + Q dt with F = [[1, −dt], [0, 1]]; update with H = [1, 0]
    from the accelerometer angle atan2(a_fwd, a_up). Defaults are the library's Q_angle = 0.001,
    Q_bias = 0.003, R_measure = 0.03, which it applies to angles in degrees: here converted to
    radians (× (π/180)²).

    On an actively balanced robot the accelerometer's angle is not the tilt: the base
    accelerates at about g·θ against the lean, and atan2(a_fwd, a_up) ≈ θ + ẍ/g − (h/g)·θ̈
    hardly sees θ. With these defaults the filter trusts that angle within a fraction of a
    second and its bias state integrates the error. On the seed's robot it falls at about
    5 s even with noise-free sensors (see the tutorial, section 5). The complementary filter
    with a slow τ and the EKF, which models ẍ, do not.
    """

    kind = TILT_KALMAN

    def __init__(self, suite: SensorSuite, q_angle: float = 0.001 * (math.pi / 180) ** 2,
                 q_bias: float = 0.003 * (math.pi / 180) ** 2,
                 r_measure: float = 0.03 * (math.pi / 180) ** 2, velocity_filter: float = 0.02):
        self.q_angle = nonnegative("q_angle", q_angle, "rad^2/s")
        self.q_bias = nonnegative("q_bias", q_bias, "rad^2/s^3")
        self.r_measure = positive("r_measure", r_measure, "rad^2")
        super().__init__(suite, velocity_filter)

    def _gains(self) -> tuple[float, float, float, float]:
        return (1.0, self.q_angle, self.q_bias, self.r_measure)

    @property
    def angle(self) -> float:
        """The angle estimate (rad)."""
        return self.fs[2]

    @property
    def bias(self) -> float:
        """The gyro-bias estimate (rad/s)."""
        return self.fs[4]

    @property
    def P(self) -> FloatArray:
        """The 2 × 2 covariance of (angle, bias)."""
        return np.array(self.fs[5:9]).reshape(2, 2)
