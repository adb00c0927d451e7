"""Kalman filters on the robot: linear (KF) and extended (EKF), state z = [x, ẋ, θ, θ̇, b_g, d].

b_g is the gyro's bias; d is the unmodelled horizontal force on the base over the last period
(N). The filter must carry d because the accelerometer feels it: the same force that moves the
state between samples is in the specific force measured at the end of the period. Without it
the filter's measurement and process noises are correlated and it is inconsistent (measured on
the seed's robot with 0.3 N of force noise: NIS ≈ 43 where 4 is right).

Textbook names (x/z, P, F, Q, H, R, K, S, ν); the steps are compiled loops
(:mod:`upright.estimate._kf`, :mod:`upright.estimate._ekf`) wrapped by the filter objects.

Models. :class:`RobotFilterModel` is the robot's own nonlinear dynamics (RK4 over the period with
the applied force, the gyro bias a random walk) and the nonlinear measurement model of
:mod:`upright.sense.sensors` (accelerometer with the base's and the body's accelerations,
gyro + bias,
encoder), with analytic Jacobians: F = I + A dt + (A dt)²/2 from the closed-form ∂f/∂x of
:meth:`Robot.jacobian`, and H by the chain rule through ẍ(x, u), θ̈(x, u).
:class:`LinearFilterModel` is its linearisation about upright, discretised exactly (ZOH).

Noise covariances come from the sensors' datasheet numbers (:func:`noise_covariances`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg import expm

from upright._checks import FloatArray, covariance, positive
from upright._codes import ENC_MOTOR, ENC_NONE, ENC_RAIL
from upright.errors import ParameterError
from upright.plants.robot import Robot
from upright.plants.wheeled import WheeledRobot
from upright.sense.sensors import SensorSuite

__all__ = [
    "EkfArrays",
    "ExtendedKalmanFilter",
    "KalmanFilter",
    "LinearFilterModel",
    "RobotFilterModel",
    "SteadyStateKalman",
    "noise_covariances",
]

N_Z = 6  # [x, ẋ, θ, θ̇, gyro bias, disturbance force]


@dataclass(frozen=True, eq=False)
class RobotFilterModel:
    """The nonlinear process and measurement models of the seed's robot with its sensors.

    f: RK4 (``substeps`` per period) on the robot's dynamics under the held force u (the new
    period's disturbance has mean 0); the bias carries over. F: I + A dt + (A dt)²/2 with the
    closed-form A at z; the last period's disturbance does not carry over. h: the accelerometer
    (with ẍ, θ̈ under u + d), the gyro + bias, the encoder. H: by the chain rule through
    ẍ(x, u + d) and θ̈(x, u + d). All compiled (:mod:`upright.estimate._ekf`) from the plant's
    own ``accel`` and closed-form Jacobian, chosen by its ``kernel_kind``.
    """

    robot: Any  # a Plant with a kernel_kind: Robot or WheeledRobot
    suite: SensorSuite
    substeps: int = 2
    prm: tuple[Any, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        imu, enc = self.suite.imu, self.suite.encoder
        if imu is None:
            raise ParameterError("sensors", self.suite, "an IMU for the Kalman filters")
        kind = ENC_NONE if enc is None else (ENC_RAIL if enc.mount == "rail" else ENC_MOTOR)
        meas = np.array([imu.height, self.robot.gravity, float(kind),
                         enc.wheel_radius if enc is not None else 1.0, self.robot.com_height])
        from upright.estimate._ekf import robot_prm  # numba: imported when first used

        object.__setattr__(self, "prm", robot_prm(self.robot.kernel_kind,
                                                  self.robot.kernel_params, meas,
                                                  int(self.substeps)))

    def f(self, z: FloatArray, u: float, dt: float) -> FloatArray:
        """z one period later."""
        from upright.estimate._ekf_kinds import kernels_for

        return kernels_for(self.prm).f(np.asarray(z, np.float64), float(u), float(dt), self.prm)  # type: ignore[no-any-return]  # numba dispatcher

    def F(self, z: FloatArray, u: float, dt: float) -> FloatArray:
        """∂f/∂z."""
        from upright.estimate._ekf_kinds import kernels_for

        return kernels_for(self.prm).F(np.asarray(z, np.float64), float(u), float(dt), self.prm)  # type: ignore[no-any-return]  # numba dispatcher

    def h(self, z: FloatArray, u: float) -> FloatArray:
        """The measurement the sensors would give at z (no noise, no bias but the gyro's)."""
        from upright.estimate._ekf_kinds import kernels_for

        return kernels_for(self.prm).h(np.asarray(z, np.float64), float(u), self.prm)  # type: ignore[no-any-return]  # numba dispatcher

    def H(self, z: FloatArray, u: float) -> FloatArray:
        """∂h/∂z."""
        from upright.estimate._ekf_kinds import kernels_for

        return kernels_for(self.prm).H(np.asarray(z, np.float64), float(u), self.prm)  # type: ignore[no-any-return]  # numba dispatcher

    def impulse(self, z: FloatArray) -> FloatArray:
        """dz per N·s of a horizontal impulse at the centre of mass: M(θ)⁻¹(1, −l cos θ)."""
        from upright.estimate._ekf_kinds import kernels_for

        return kernels_for(self.prm).impulse(np.asarray(z, np.float64), self.prm)  # type: ignore[no-any-return]  # numba dispatcher


class EkfArrays(NamedTuple):
    """:meth:`ExtendedKalmanFilter.kernel_arrays`: what the compiled step reads and writes."""

    prm: tuple[Any, ...]
    z: FloatArray
    P: FloatArray
    Q: FloatArray
    Rd: FloatArray
    rejections: Any
    repeats: Any
    previous: FloatArray
    stuck_mask: Any
    innovation: FloatArray
    counts: Any


@dataclass(frozen=True, eq=False)
class LinearFilterModel:
    """z' = Ad z + Bd u, y = C z + D u + y0: the robot's models linearised about upright
    (y0 is the accelerometer's g on its up axis) and discretised exactly at ``dt``."""

    Ad: FloatArray
    Bd: FloatArray
    C: FloatArray
    D: FloatArray
    y0: FloatArray
    dt: float
    channels: tuple[str, ...] = ()
    """The names of the rows of C (the suite's channels), empty when unknown."""

    @classmethod
    def from_robot(cls, robot: Robot, suite: SensorSuite, dt: float) -> LinearFilterModel:
        """Linearise :class:`RobotFilterModel` at z = 0, u = 0 and discretise (ZOH)."""
        dt = positive("dt", dt, "s")
        nonlinear = RobotFilterModel(robot, suite)
        model = robot.linearize()
        block = np.zeros((5, 5))
        block[:4, :4], block[:4, 4:] = model.A * dt, model.B * dt
        E = expm(block)
        Ad, Bd = np.eye(N_Z), np.zeros((N_Z, 1))
        Ad[:4, :4], Bd[:4] = E[:4, :4], E[:4, 4:]
        Ad[5, 5] = 0.0  # each period draws a new disturbance
        zero = np.zeros(N_Z)
        C = nonlinear.H(zero, 0.0)
        y0 = nonlinear.h(zero, 0.0)
        eps = 1e-6  # D = ∂h/∂u, exact for this h (it is linear in u) up to rounding
        D = ((nonlinear.h(zero, eps) - nonlinear.h(zero, -eps)) / (2 * eps)).reshape(-1, 1)
        return cls(Ad=Ad, Bd=Bd, C=C, D=D, y0=y0, dt=dt, channels=tuple(suite.channels))

    @property
    def prm(self) -> tuple[Any, ...]:
        """The parameters of the compiled model functions
        (:func:`upright.estimate._ekf.linear_prm`)."""
        from upright.estimate._ekf import linear_prm

        return linear_prm(self.Ad, self.Bd, self.C, self.D, self.y0)

    def f(self, z: FloatArray, u: float, dt: float) -> FloatArray:
        """Ad z + Bd u."""
        self._check(dt)
        return self.Ad @ z + self.Bd[:, 0] * u

    def F(self, z: FloatArray, u: float, dt: float) -> FloatArray:
        """Ad."""
        return self.Ad

    def h(self, z: FloatArray, u: float) -> FloatArray:
        """C z + D u + y0."""
        return self.C @ z + self.D[:, 0] * u + self.y0

    def H(self, z: FloatArray, u: float) -> FloatArray:
        """C."""
        return self.C

    def _check(self, dt: float) -> None:
        if abs(dt - self.dt) > 1e-12 * self.dt:
            raise ParameterError("dt", dt, f"the period the model was discretised at, {self.dt}")


def chi2_1_quantile(p: float) -> float:
    """The p-quantile of χ² with one degree of freedom: (Φ⁻¹((1 + p)/2))², a squared standard
    normal (the standard library's inverse normal CDF; no scipy.stats at import)."""
    return NormalDist().inv_cdf(0.5 * (1.0 + p)) ** 2


def noise_covariances(suite: SensorSuite, robot: Robot | WheeledRobot, rate: float, *,
                      force_sigma: float = 0.3) -> tuple[FloatArray, FloatArray]:
    """Q (6 × 6) and R (channels × channels) from the sensors' datasheet numbers.

    R per channel: white noise (N²·B), the per-run bias spread (σ_b², which the filter cannot
    separate from noise, except the gyro's, which it estimates) and the quantisation step
    (lsb²/12); on the up axis also the scale error on g ((σ_s g)²). Q: an unmodelled force of
    ``force_sigma`` N, white from one period to the next and held over each, entering like the
    drive force (through the ZOH B_d; :class:`~upright.actuate.saturation.ForceNoise` is exactly
    this),
    and the gyro bias random walk (σ_w² dt).
    """
    dt = 1.0 / positive("rate", rate, "Hz")
    imu = suite.imu
    if imu is None:
        raise ParameterError("sensors", suite, "an IMU for the Kalman filters")
    a, gy = imu.accel, imu.gyro
    g = robot.gravity
    var = [a.sigma(imu.bandwidth) ** 2 + a.bias_sigma**2 + a.lsb**2 / 12,
           a.sigma(imu.bandwidth) ** 2 + a.bias_sigma**2 + a.lsb**2 / 12 + (a.scale_sigma * g) ** 2,
           gy.sigma(imu.bandwidth) ** 2 + gy.lsb**2 / 12]
    enc = suite.encoder
    if enc is not None:
        step = enc.radians_per_count * (enc.wheel_radius if enc.mount == "rail" else 1.0)
        var.append(step**2 / 12)
    from upright.control.design import discretize

    G = np.concatenate([discretize(robot.linearize(), dt).B[:, 0], [0.0, 1.0]])
    Q = np.outer(G, G) * force_sigma**2  # a force held one period moves x and is d
    Q[4, 4] = gy.bias_walk**2 * dt
    Q += np.eye(N_Z) * 1e-16  # keeps P positive definite in every direction
    return Q, np.diag(var)


def default_P0(gyro_bias_sigma: float = math.radians(1.0), force_sigma: float = 0.3
               ) -> FloatArray:
    """Initial covariance: the state known to 1e-3 (SI), the bias to its datasheet spread."""
    return np.diag([1e-6, 1e-6, 1e-6, 1e-6, gyro_bias_sigma**2, force_sigma**2])


class KalmanFilter:
    """The linear Kalman filter on a :class:`LinearFilterModel` (batch update, Joseph form),
    with the EKF's outlier gate (:func:`upright.estimate._kf.gate`): a channel whose sample is
    missing, or whose innovation fails ν²/S > χ²₁(``gate``) alone, takes no part in that
    update, so one wild gyro sample cannot throw the estimate; ``gate=None`` turns it off
    (non-finite samples are still left out)."""

    def __init__(self, model: LinearFilterModel, Q: FloatArray, R: FloatArray,
                 P0: FloatArray | None = None, *, gate: float | None = 0.9999,
                 max_rejections: int = 1) -> None:
        self.model = model
        ny = model.C.shape[0]
        self.Q = covariance("Q", Q, 6)
        self.R = covariance("R", R, ny, definite=True)
        self.P0 = default_P0() if P0 is None else covariance("P0", P0, 6)
        if gate is not None and not 0.0 < gate < 1.0:
            raise ParameterError("gate", gate, "a probability in (0, 1), or None for no gate")
        if isinstance(max_rejections, bool) or not isinstance(max_rejections, int) \
                or max_rejections < 0:
            raise ParameterError("max_rejections", max_rejections, "an integer >= 0")
        self.threshold = math.inf if gate is None else chi2_1_quantile(gate)
        self.max_rejections = max_rejections
        self.reset(np.zeros(4))

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels the filter's model measures, in the order y holds them."""
        return self.model.channels

    def reset(self, x0: FloatArray) -> None:
        """Start at x0 (zero bias, zero disturbance) with covariance P0."""
        self.z = np.concatenate([np.asarray(x0, dtype=np.float64), [0.0, 0.0]])
        self.P = np.ascontiguousarray(self.P0, dtype=np.float64).copy()
        self.rejections = np.zeros(self.model.C.shape[0], dtype=np.int64)

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """Predict with u over dt, update with y; returns [x, ẋ, θ, θ̇].

        The textbook predict then Joseph-form update (P⁻ = F P Fᵀ + Q; K = P⁻Hᵀ S⁻¹;
        P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ), as plain loops in a
        fixed order (:mod:`upright.estimate._kf`): the exported C repeats it to the last bit."""
        m = self.model
        m._check(dt)
        y = _measurements(y, m)
        from upright.estimate._kf import kf_step

        kf_step(self.z, self.P, y, float(u), m.Ad,
                m.Bd[:, 0].copy(), m.C, m.D[:, 0].copy(), m.y0, self.Q, self.R,
                self.threshold, self.max_rejections, self.rejections)
        return self.z[:4].copy()


def _measurements(y: FloatArray, model: LinearFilterModel) -> FloatArray:
    """y as contiguous float64, one value per row of C (the compiled update reads exactly
    that many: a vector of another length is refused, never read past its end)."""
    y = np.ascontiguousarray(y, dtype=np.float64)
    if y.shape != (model.C.shape[0],):
        raise ParameterError("y", f"shape {y.shape}", f"{model.C.shape[0]} values, one per "
                             f"channel {model.channels or ''}".rstrip())
    return y


class SteadyStateKalman:
    """The Kalman filter with its gain at steady state: K∞ = P Cᵀ (C P Cᵀ + R)⁻¹ with P the
    prior covariance of the discrete Riccati equation's solution. What microcontrollers run:
    a fixed gain, no covariance to propagate (and no loss of precision in float arithmetic).
    The full :class:`KalmanFilter` reaches this gain within a second or so."""

    def __init__(self, model: LinearFilterModel, Q: FloatArray, R: FloatArray) -> None:
        from scipy.linalg import solve_discrete_are

        self.model = model
        self.Q = covariance("Q", Q, 6)
        self.R = covariance("R", R, model.C.shape[0], definite=True)
        try:
            P = solve_discrete_are(model.Ad.T, model.C.T, self.Q, self.R)
        except (np.linalg.LinAlgError, ValueError):
            raise ParameterError("model", f"{model.C.shape[0]} channels {model.channels}",
                                 f"a model whose states the channels {model.channels} observe "
                                 "(no steady-state gain exists: use KalmanFilter or add the "
                                 "encoder)") from None
        S = model.C @ P @ model.C.T + self.R
        self.K = np.ascontiguousarray(np.linalg.solve(S, model.C @ P).T)
        self.reset(np.zeros(4))

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels the filter's model measures, in the order y holds them."""
        return self.model.channels

    def reset(self, x0: FloatArray) -> None:
        """Start at x0 (zero bias, zero disturbance)."""
        self.z = np.concatenate([np.asarray(x0, dtype=np.float64), [0.0, 0.0]])

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """Predict with u over dt, correct with the fixed gain; returns [x, ẋ, θ, θ̇]."""
        m = self.model
        m._check(dt)
        y = _measurements(y, m)
        from upright.estimate._kf import steady_step

        steady_step(self.z, y, float(u), m.Ad,
                    m.Bd[:, 0].copy(), m.C, m.D[:, 0].copy(), m.y0, self.K)
        return self.z[:4].copy()


@dataclass
class EkfCounters:
    """What the EKF skipped, and why (per channel)."""

    nonfinite: dict[str, int] = field(default_factory=dict)
    gated: dict[str, int] = field(default_factory=dict)
    stuck: dict[str, int] = field(default_factory=dict)
    widened: int = 0
    repaired_covariance: int = 0


class ExtendedKalmanFilter:
    """The EKF of the seed, guarded as flight stacks guard theirs.

    Each tick: predict z with the model and the applied force, then update channel by channel
    (sequential scalar Joseph updates, linearised once about the prediction, which equals the
    batch update; R must be diagonal). A channel is skipped — prediction only for it, and
    counted — when it is non-finite (dropout), when it repeats exactly for ``stuck_samples``
    ticks (a stuck IMU axis; encoders may repeat), or when its innovation fails the gate
    ν²/S > χ²₁(``gate``) (a wild sample). When two channels fail at once, or one fails again
    after ``max_rejections`` rejections, the model, not a sensor, is wrong — an unmodelled
    push: P is widened by an impulse of ``push_sigma`` N·s at the centre of mass some time in
    the last period (velocities and the positions they moved) and every channel is taken
    (counted as ``widened``). P is kept symmetric and positive definite.

    The step is compiled (:mod:`upright.estimate._ekf`) for any model with a ``prm`` record
    (:class:`RobotFilterModel`, :class:`LinearFilterModel`). Diagnostics per step:
    ``innovation`` (nan where skipped), ``nis`` = νᵀS⁻¹ν over the channels used, ``P``, ``z``.
    """

    def __init__(self, model: Any, Q: FloatArray, R: FloatArray, *, channels: tuple[str, ...],
                 P0: FloatArray | None = None, gate: float = 0.9999, max_rejections: int = 1,
                 push_sigma: float = 1.0, stuck_samples: int = 5,
                 stuck_channels: tuple[str, ...] = ("accel_fwd", "accel_up", "gyro")) -> None:
        if not 0.0 < gate < 1.0:
            raise ParameterError("gate", gate, "a probability in (0, 1)")
        self.model = model
        ny = len(channels)
        self.R = np.asarray(R, dtype=np.float64)
        if self.R.shape != (ny, ny):
            raise ParameterError("R", self.R.shape, f"{ny} x {ny}")
        if np.count_nonzero(self.R - np.diag(np.diag(self.R))):
            raise ParameterError("R", self.R.tolist(), "a diagonal matrix (independent channels)")
        self.R = covariance("R", self.R, ny, definite=True)
        if np.shape(Q) != (N_Z, N_Z):
            raise ParameterError("Q", np.shape(Q),
                                 f"{N_Z} x {N_Z} (state [x, ẋ, θ, θ̇, b, d])")
        self.Q = covariance("Q", Q, N_Z)
        self.channels = tuple(channels)
        self._y_shape = (len(self.channels),)
        self.P0 = default_P0() if P0 is None else np.asarray(P0, dtype=np.float64)
        self.threshold = chi2_1_quantile(gate)
        self.max_rejections = int(max_rejections)
        self.push_sigma = positive("push_sigma", push_sigma, "N*s")
        self.stuck_samples = int(stuck_samples)
        self._stuck_mask = np.array([c in stuck_channels for c in channels])
        self._Rd = np.ascontiguousarray(np.diag(self.R))
        self._prm = model.prm
        self.reset(np.zeros(4))

    def reset(self, x0: FloatArray) -> None:
        """Start at x0 (zero bias and disturbance) with covariance P0; clear the counters."""
        ny = len(self.channels)
        self.z = np.concatenate([np.asarray(x0, dtype=np.float64), [0.0, 0.0]])
        self.P = self.P0.copy()
        self._counts = np.zeros((4, ny), dtype=np.int64)
        self._rejections = np.zeros(ny, dtype=np.int64)
        self._repeats = np.zeros(ny, dtype=np.int64)
        self._previous = np.full(ny, np.nan)
        self.innovation = np.full(ny, np.nan)
        self.nis = math.nan

    def kernel_arrays(self) -> EkfArrays:
        """The filter's model parameters, run state and bookkeeping as the compiled step
        reads and writes them (the arrays themselves, not copies: an engine that steps them
        leaves the filter where it left them)."""
        return EkfArrays(self._prm, self.z, self.P, self.Q, self._Rd, self._rejections,
                         self._repeats, self._previous, self._stuck_mask, self.innovation,
                         self._counts)

    def gate(self) -> FloatArray:
        """[χ² threshold, push variance, rejections before the model is doubted, samples
        before an axis is called stuck], as the compiled engines read them."""
        return np.array([self.threshold, self.push_sigma**2, self.max_rejections,
                         self.stuck_samples], dtype=np.float64)

    def step_arguments(self, y: FloatArray, u: float, dt: float) -> tuple[Any, ...]:
        """The compiled step's arguments (:func:`upright.estimate._ekf.ekf_step`): this
        filter's arrays, y, u and dt."""
        a = self.kernel_arrays()
        return (a.prm, a.z, a.P, y, float(u), float(dt), a.Q, a.Rd, self.threshold,
                self.max_rejections, self.push_sigma**2, a.rejections, a.repeats, a.previous,
                a.stuck_mask, self.stuck_samples, a.innovation, a.counts)

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray:
        """Predict with u over dt, update with the usable channels of y; returns [x, ẋ, θ, θ̇]."""
        if y.shape != self._y_shape or y.dtype != np.float64:
            raise ParameterError("y", y.shape,
                                 f"float64 values, one per channel {self.channels}")
        from upright.estimate._ekf_kinds import kernels_for  # compiled when first stepped

        self.nis = kernels_for(self._prm).step(*self.step_arguments(y, u, dt))
        return self.z[:4].copy()

    @property
    def counters(self) -> EkfCounters:
        """What was skipped, per channel, and how often P was widened or repaired."""
        def table(row: int) -> dict[str, int]:
            return {c: int(n) for c, n in zip(self.channels, self._counts[row], strict=True)
                    if n}

        return EkfCounters(nonfinite=table(0), gated=table(1), stuck=table(2),
                           widened=int(self._counts[3, 0]),
                           repaired_covariance=int(self._counts[3, 1]))

    @property
    def gyro_bias(self) -> float:
        """The estimated gyro bias (rad/s)."""
        return float(self.z[4])

    @property
    def disturbance(self) -> float:
        """The estimated unmodelled force over the last period (N)."""
        return float(self.z[5])

    def diagnostics(self) -> dict[str, Any]:
        """This step's innovation, NIS, covariance and full state (the filter's own arrays:
        copy them to keep them)."""
        return {"innovation": self.innovation, "nis": self.nis, "z": self.z, "P": self.P}
