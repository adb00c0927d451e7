"""Sensors, sampled at the control instants from the true state, its derivative and the input.

A sensor suite returns one measurement vector per tick, its channels named in ``channels``; a
channel that has no value this tick (a dropout) is ``nan``. Randomness comes only from the run's
generator, passed to ``reset`` (per-run draws: biases, scale errors) and ``sample`` (noise).

IMU geometry (DESIGN.md): an IMU at height h above the axle along the body, axes forward/up,
measures the specific force of that point,

    a_fwd = ẍ cos θ − h θ̈ + g sin θ,     a_up = −ẍ sin θ − h θ̇² + g cos θ,

so that at rest atan2(a_fwd, a_up) = θ, and the gyroscope reads θ̇ (+ bias + noise). A wheel
encoder on the motor reads the wheel's rotation relative to the body, x/r + θ; on a rail it reads
x itself.

Noise: a white-noise density N (unit/√Hz) through the DLPF, a second-order low-pass of
bandwidth B, read at the loop's period (:mod:`upright.sense.dlpf`): a standard deviation
N·√(1.11 B) per sample (the MPU-6050's datasheet quotes N·√B, 0.005 °/s/√Hz × √100 Hz =
0.05 °/s RMS for DLPF_CFG = 2, a brick wall's), neighbouring samples correlated as the filter
makes them, and the noise above a slow loop's Nyquist frequency folded down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.errors import ParameterError

__all__ = ["MPU6050", "Axis", "FullState", "Imu", "SensorState", "SensorSuite", "WheelEncoder"]

G0 = 9.80665  # m/s² per g (the datasheet's g)


@dataclass(frozen=True)
class Axis:
    """One sensing axis: what the datasheet says about it.

    Parameters
    ----------
    noise_density : float
        White noise, unit/√Hz (≥ 0).
    bias_sigma : float
        Standard deviation of the constant bias drawn per run (unit, ≥ 0).
    bias_walk : float
        Bias random walk, unit/√s (≥ 0).
    scale_sigma : float
        Standard deviation of the scale-factor error drawn per run (fraction, ≥ 0).
    full_scale : float
        The reading clips at −full_scale and full_scale − lsb (unit, > 0): a two's-complement
        register's −32768 and +32767 counts when full_scale = 32768 lsb.
    lsb : float
        Quantisation step (unit, ≥ 0; 0 = none).
    """

    noise_density: float
    bias_sigma: float = 0.0
    bias_walk: float = 0.0
    scale_sigma: float = 0.0
    full_scale: float = math.inf
    lsb: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_density", "bias_sigma", "bias_walk", "scale_sigma", "lsb"):
            object.__setattr__(self, name, nonnegative(name, getattr(self, name)))
        if not (isinstance(self.full_scale, int | float) and self.full_scale > 0):
            raise ParameterError("full_scale", self.full_scale, "a number > 0 (inf: no clip)")

    def sigma(self, bandwidth: float) -> float:
        """Per-sample white-noise standard deviation behind a DLPF of this bandwidth (Hz): the
        density times the root of the filter's equivalent noise bandwidth
        (:data:`upright.sense.dlpf.ENBW` times the bandwidth)."""
        from upright.sense.dlpf import ENBW

        return self.noise_density * math.sqrt(ENBW * bandwidth)


@dataclass(frozen=True)
class Imu:
    """A two-axis accelerometer and a gyroscope on the body at ``height`` above the axle.

    ``bandwidth`` is the low-pass bandwidth in Hz (the MPU-6050's DLPF setting): the noise is
    white noise of each axis's density through that filter, read at the loop's period
    (:mod:`upright.sense.dlpf`: correlated from tick to tick, σ = density·√(1.11·bandwidth)
    per sample). It must not exceed half the sample rate of the loop.
    """

    accel: Axis
    gyro: Axis
    height: float = 0.1
    bandwidth: float = 94.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "height", nonnegative("height", self.height, "m"))
        object.__setattr__(self, "bandwidth", positive("bandwidth", self.bandwidth, "Hz"))


GYRO_RANGES = {250: (0, 131.0), 500: (1, 65.5), 1000: (2, 32.8), 2000: (3, 16.4)}
"""The MPU-6050's gyro full-scale ranges (°/s): (FS_SEL, sensitivity in LSB/(°/s)), from the
Product Specification rev 3.4, section 6.1; the firmware and the drivers write FS_SEL from it."""
ACCEL_RANGES = {2: (0, 16384.0), 4: (1, 8192.0), 8: (2, 4096.0), 16: (3, 2048.0)}
"""The accelerometer's (g): (AFS_SEL, sensitivity in LSB/g), section 6.2."""
DLPF_HZ = {260: 0, 184: 1, 94: 2, 44: 3, 21: 4, 10: 5, 5: 6}
"""The digital low-pass filter's accelerometer bandwidths (Hz): DLPF_CFG (Register Map rev 4.2,
register 26)."""


def nearest_dlpf(bandwidth: float) -> int:
    """The DLPF bandwidth (Hz, a key of :data:`DLPF_HZ`) nearest ``bandwidth``: what the
    firmware and the drivers set for a config's ``[sensors.imu] bandwidth``."""
    return min(DLPF_HZ, key=lambda hz: abs(hz - bandwidth))


def MPU6050(*, height: float = 0.1, bandwidth: float = 94.0, calibrated: bool = True,
            gyro_range: int = 250, accel_range: int = 2) -> Imu:
    """The InvenSense MPU-6050 (Product Specification rev 3.4) at ±``gyro_range`` °/s and
    ±``accel_range`` g (default ±250 °/s and ±2 g, the part's reset values; the exported
    sketch and the Pi's driver set the part to the config's, so they run what was simulated).

    Gyro: rate noise 0.005 °/s/√Hz, sensitivity 131 LSB/(°/s) at ±250 °/s (:data:`GYRO_RANGES`
    at the others), scale tolerance ±3 % (σ = 1 %), zero-rate output ±20 °/s. Accelerometer:
    noise 400 µg/√Hz, 16384 LSB/g at ±2 g (:data:`ACCEL_RANGES`), scale ±3 %,
    zero-g offset ±50 mg. ``calibrated=True`` (the default, and normal practice) models the
    residual after start-up calibration: gyro bias σ = 1 °/s, accelerometer bias σ = 1 mg;
    ``False`` uses the raw tolerances as 2σ (10 °/s, 25 mg). Bias random walks: gyro
    0.01 °/s/√s, accelerometer 0.05 mg/√s (typical for this class of part; not in the
    datasheet). DLPF default 94 Hz (DLPF_CFG = 2).
    """
    if isinstance(gyro_range, bool) or gyro_range not in GYRO_RANGES:
        raise ParameterError("gyro_range", gyro_range, f"one of {sorted(GYRO_RANGES)} (°/s)")
    if isinstance(accel_range, bool) or accel_range not in ACCEL_RANGES:
        raise ParameterError("accel_range", accel_range, f"one of {sorted(ACCEL_RANGES)} (g)")
    deg = math.pi / 180.0
    gyro_lsb, accel_lsb = deg / GYRO_RANGES[gyro_range][1], G0 / ACCEL_RANGES[accel_range][1]
    gyro = Axis(noise_density=0.005 * deg, bias_sigma=(1.0 if calibrated else 10.0) * deg,
                bias_walk=0.01 * deg, scale_sigma=0.01, full_scale=32768 * gyro_lsb,
                lsb=gyro_lsb)  # the int16 register: −32768 to +32767 counts
    accel = Axis(noise_density=400e-6 * G0, bias_sigma=(1e-3 if calibrated else 25e-3) * G0,
                 bias_walk=0.05e-3 * G0, scale_sigma=0.01, full_scale=32768 * accel_lsb,
                 lsb=accel_lsb)
    return Imu(accel=accel, gyro=gyro, height=height, bandwidth=bandwidth)


@dataclass(frozen=True)
class WheelEncoder:
    """A quadrature encoder: ``counts_per_rev`` counts per motor revolution on all four edges
    of both channels (the vendors' figure: Pololu's 48 for a 12-line encoder), through
    ``gear_ratio`` to a wheel of ``wheel_radius`` (m), read by a decoder that counts
    ``decoding`` edges a cycle (4: every edge, as upright's Pi driver does; 2: channel A's,
    as the Uno's sketch does with two interrupt pins; 1: A's rising edges): the reading's
    step is the decoder's. ``mount="motor"`` reads x/r + θ (the wheel relative to the body),
    ``"rail"`` reads x. Counts are whole numbers (quantised)."""

    counts_per_rev: float = 1000.0
    gear_ratio: float = 1.0
    wheel_radius: float = 0.04
    mount: Literal["motor", "rail"] = "motor"
    decoding: int = 4

    def __post_init__(self) -> None:
        positive("counts_per_rev", self.counts_per_rev)
        positive("gear_ratio", self.gear_ratio)
        positive("wheel_radius", self.wheel_radius, "m")
        if self.mount not in ("motor", "rail"):
            raise ParameterError("mount", self.mount, "'motor' or 'rail'")
        if self.decoding not in (1, 2, 4):
            raise ParameterError("decoding", self.decoding, "1, 2 or 4 edges a quadrature cycle")

    @property
    def counts_per_wheel_rev(self) -> float:
        """Counts the decoder makes a wheel turn."""
        return self.counts_per_rev * self.gear_ratio * self.decoding / 4

    @property
    def radians_per_count(self) -> float:
        """The wheel angle of one count (rad)."""
        return 2.0 * math.pi / self.counts_per_wheel_rev

    def angle(self, x: FloatArray) -> float:
        """The ideal reading in wheel radians (motor) or metres (rail)."""
        if self.mount == "rail":
            return float(x[0])
        return float(x[0] / self.wheel_radius + x[2])

    def counts(self, x: FloatArray) -> int:
        """The quantised count."""
        step = self.radians_per_count if self.mount == "motor" else (
            self.radians_per_count * self.wheel_radius)
        return math.floor(self.angle(x) / step + 0.5)


@dataclass(frozen=True)
class FullState:
    """The true state, optionally with white noise of ``sigma`` (4 numbers, SI) per sample."""

    sigma: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


@dataclass
class SensorState:
    """One run of a :class:`SensorSuite`: this run's biases (they walk) and scale factors, and
    the last sample (what a stuck channel repeats). Created by :meth:`SensorSuite.reset`."""

    bias: FloatArray
    scale: FloatArray
    last: FloatArray | None = None
    noise: FloatArray = field(default_factory=lambda: np.zeros((2, 0)))
    """The DLPF noise's predicted state per axis (two rows, :func:`upright.sense.dlpf.
    innovations`): a run starts it at rest, as the part does at power-up (its transient
    lasts a few ticks)."""

    def __post_init__(self) -> None:
        if self.noise.shape != (2, self.bias.size):
            self.noise = np.zeros((2, self.bias.size))

    @property
    def gyro_bias(self) -> float:
        """This run's true gyro bias now (rad/s; nan without an IMU)."""
        return float(self.bias[2]) if self.bias.size == 3 else math.nan


@dataclass(frozen=True, eq=False)
class SensorSuite:
    """What the robot measures each tick: channels ``accel_fwd, accel_up, gyro, encoder`` (IMU
    and encoder; m/s², m/s², rad/s, and rad or m), or ``x, x_dot, theta, theta_dot``
    (FullState). Faults can be injected per channel: ``dropouts`` (t0, t1) give nan, ``stuck``
    (t0, t1) hold the last value, ``outliers`` (t, value) replace one sample.

    A description, valid from construction; a run's draws and memory are the
    :class:`SensorState` that :meth:`reset` creates and :meth:`sample` advances."""

    imu: Imu | None = None
    encoder: WheelEncoder | None = None
    full_state: FullState | None = None
    dropouts: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    stuck: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    outliers: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.full_state is None and self.imu is None:
            raise ParameterError("sensors", self, "an IMU (and an encoder), or FullState")
        if self.full_state is not None and (self.imu or self.encoder):
            raise ParameterError("sensors", self, "either FullState or IMU + encoder")
        check_fault_channels(self)

    @property
    def channels(self) -> tuple[str, ...]:
        """The names of the measurement vector's entries."""
        if self.full_state is not None:
            return ("x", "x_dot", "theta", "theta_dot")
        names = ("accel_fwd", "accel_up", "gyro")
        return (*names, "encoder") if self.encoder is not None else names

    def check_rate(self, rate: float) -> None:
        """The IMU's bandwidth must fit below the loop's Nyquist frequency."""
        if self.imu is not None and self.imu.bandwidth > rate / 2 + 1e-9:
            raise ParameterError("imu.bandwidth", self.imu.bandwidth,
                                 f"at most half the loop rate ({rate / 2:g} Hz) so the samples "
                                 "do not alias; lower the DLPF bandwidth or raise the rate")

    def _axes(self) -> tuple[Axis, Axis, Axis]:
        assert self.imu is not None
        return (self.imu.accel, self.imu.accel, self.imu.gyro)

    @property
    def imu_params(self) -> FloatArray:
        """[bias walk, σ per sample, full scale, LSB] × (a_fwd, a_up, gyro): (4, 3), the
        description's part of :func:`upright.sense._kernels.sample_imu_encoder`."""
        if self.imu is None:
            return np.zeros((4, 3))
        axes, bandwidth = self._axes(), self.imu.bandwidth
        return np.array([[a.bias_walk for a in axes], [a.sigma(bandwidth) for a in axes],
                         [a.full_scale for a in axes], [a.lsb for a in axes]])

    def kernel_rows(self, state: SensorState, dt: float) -> FloatArray:
        """A run's IMU as the compiled engines read it, read every ``dt`` s: (16, 3) rows ×
        (a_fwd, a_up, gyro) of its scale factors, biases and bias walks, the DLPF noise's
        innovations form (:meth:`noise_rows`, 9 rows), full scale and LSB, and the DLPF
        noise's predicted state (2 rows; the engines advance it and the biases)."""
        walk, _, full_scale, lsb = self.imu_params
        return np.concatenate([np.stack([state.scale, state.bias, walk]), self.noise_rows(dt),
                               np.stack([full_scale, lsb]), state.noise])

    def noise_rows(self, dt: float) -> FloatArray:
        """:func:`dlpf_rows` × (a_fwd, a_up, gyro): the DLPF noise read every ``dt`` s."""
        return dlpf_rows(self._axes() if self.imu is not None else (), self.imu, dt)

    @property
    def encoder_params(self) -> FloatArray:
        """[kind, wheel radius, step] of :func:`upright.sense._kernels.sample_imu_encoder`
        (kind 0: no encoder, 1: on a motor shaft, 2: on a rail)."""
        enc = self.encoder
        if enc is None:
            return np.array([0.0, 1.0, 1.0])
        rail = enc.mount == "rail"
        step = enc.radians_per_count * (enc.wheel_radius if rail else 1.0)
        return np.array([2.0 if rail else 1.0, enc.wheel_radius, step])

    def reset(self, rng: np.random.Generator) -> SensorState:
        """This run's state: its biases and scale errors drawn from the run's generator."""
        if self.imu is None:
            return SensorState(bias=np.zeros(0), scale=np.zeros(0))
        axes = self._axes()
        bias = np.array([rng.normal(0.0, a.bias_sigma) for a in axes])
        scale = np.array([1.0 + rng.normal(0.0, a.scale_sigma) for a in axes])
        return SensorState(bias=bias, scale=scale)

    def sample(self, t: float, x: FloatArray, xdot: FloatArray, g: float, dt: float,
               rng: np.random.Generator, state: SensorState) -> FloatArray:
        """The measurement at time t of state x with derivative xdot (g: the plant's gravity);
        ``state`` (from :meth:`reset`) advances: the biases walk, the last sample is kept.

        Per tick the generator gives 3 normals for the bias walks, then 3 for the noise."""
        if self.full_state is not None:
            y = np.asarray(x + rng.normal(0.0, 1.0, 4) * np.asarray(self.full_state.sigma),
                           dtype=np.float64)
        else:
            from upright.sense._kernels import sample_imu_encoder  # numba: imported when first used

            assert self.imu is not None
            walk, _, full_scale, lsb = self._constants()
            y = np.empty(3 if self.encoder is None else 4)
            sample_imu_encoder(x, float(xdot[1]), float(xdot[3]), g, self.imu.height,
                               state.scale, state.bias, walk, self._dlpf(dt), full_scale, lsb,
                               rng.standard_normal(6), math.sqrt(dt), self._encoder(), y,
                               state.noise)
        if self.dropouts or self.stuck or self.outliers:
            y = self._faults(t, y, state.last)
            state.last = y.copy()
        return y

    def _constants(self) -> FloatArray:
        cached = self.__dict__.get("_imu_params")
        if cached is None:
            cached = self.imu_params
            object.__setattr__(self, "_imu_params", cached)  # derived once, never changed
        return cached

    def _dlpf(self, dt: float) -> FloatArray:
        cached = self.__dict__.get("_dlpf_rows")
        if cached is None or cached[0] != dt:
            cached = (dt, self.noise_rows(dt))
            object.__setattr__(self, "_dlpf_rows", cached)
        return cached[1]

    def _encoder(self) -> FloatArray:
        cached = self.__dict__.get("_encoder_params")
        if cached is None:
            cached = self.encoder_params
            object.__setattr__(self, "_encoder_params", cached)
        return cached

    def _faults(self, t: float, y: FloatArray, last: FloatArray | None) -> FloatArray:
        return inject_faults(self, t, y, last)


def dlpf_rows(axes: tuple[Axis, ...], imu: Imu | None, dt: float) -> FloatArray:
    """Rows Φ₀₀, Φ₀₁, Φ₁₀, Φ₁₁, K₀, K₁, C₀, C₁, σ_e of each axis's DLPF noise read every ``dt``
    s, in innovations form (:func:`upright.sense.dlpf.innovations`, σ_e scaled by the axis's
    density; one column an axis, none without an IMU)."""
    if imu is None or not axes:
        return np.zeros((9, 0))
    from upright.sense.dlpf import innovations

    Phi, K, C, unit = innovations(imu.bandwidth, dt)
    shared = np.concatenate([Phi.reshape(-1), K, C])
    return np.array([[*shared, unit * a.noise_density] for a in axes]).T


def check_fault_channels(suite: Any) -> None:
    """Every injected fault names one of ``suite``'s channels."""
    for faults in (suite.dropouts, suite.stuck, suite.outliers):
        for name in faults:
            if name not in suite.channels:
                raise ParameterError("fault channel", name, f"one of {suite.channels}")


def inject_faults(suite: Any, t: float, y: FloatArray, last: FloatArray | None) -> FloatArray:
    """``suite``'s faults at time t on the sample y (``last``: the previous sample): a stuck
    channel repeats, an outlier replaces one sample, a dropout is nan."""
    channels = suite.channels
    for name, spans in suite.stuck.items():
        i = channels.index(name)
        if last is not None and any(a <= t < b for a, b in spans):
            y[i] = last[i]
    for name, hits in suite.outliers.items():
        i = channels.index(name)
        for when, value in hits:
            if abs(t - when) < 1e-9:
                y[i] = value
    for name, spans in suite.dropouts.items():
        i = channels.index(name)
        if any(a <= t < b for a, b in spans):
            y[i] = math.nan
    return y
