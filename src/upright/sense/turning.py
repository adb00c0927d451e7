"""The turning robot's sensors: an IMU on the body and an encoder on each wheel's motor.

The IMU at height h along the body's up axis measures the specific force of its point along the
body's forward and up axes, its rate about the axle and about the body's up axis. With v̇ the
axle's acceleration along the heading (:mod:`upright.plants.diffdrive`'s state), s = sin θ,
c = cos θ:

    a_fwd = v̇ c − h θ̈ + g s + h s c ψ̇²
    a_up  = −v̇ s − h θ̇² + g c − h s² ψ̇²
    gyro  = θ̇,   gyro_z = ψ̇ c

— the planar IMU's readings (:mod:`upright.sense.sensors`) and the turn's centripetal
acceleration of a point h s behind the axle's vertical (the turn's lateral accelerations lie
along the axle, which no channel reads). ``tests/test_diffdrive.py`` derives them again in
sympy from the point's position in the world. Each wheel's encoder reads that wheel's rotation
relative to the body, (x ∓ bψ)/r + θ (left −, right +), in whole counts. Noise, biases (drawn
per run, walking), scale errors, clipping and quantisation as the planar suite's, the yaw gyro
with the gyro's datasheet numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from upright._checks import FloatArray, positive
from upright.errors import ParameterError
from upright.sense.sensors import (
    Imu,
    SensorState,
    SensorSuite,
    WheelEncoder,
    check_fault_channels,
    dlpf_rows,
    inject_faults,
)

__all__ = ["TURNING_CHANNELS", "Sensors", "TurningSensors", "turning_readings"]

TURNING_CHANNELS = ("accel_fwd", "accel_up", "gyro", "gyro_z", "encoder_left", "encoder_right")


def turning_readings(x: FloatArray, xdot: FloatArray, g: float, h: float) -> FloatArray:
    """The ideal IMU readings [a_fwd, a_up, gyro, gyro_z] of the turning robot's state x and
    its derivative (the module docstring)."""
    theta, omega, r_ = x[2], x[3], x[5]
    s, c = math.sin(theta), math.cos(theta)
    vdot, thdd = xdot[1], xdot[3]
    return np.array([vdot * c - h * thdd + g * s + h * s * c * r_ * r_,
                     -vdot * s - h * omega * omega + g * c - h * s * s * r_ * r_,
                     omega, r_ * c])


@dataclass(frozen=True, eq=False)
class TurningSensors:
    """An IMU (``imu``) and a motor-shaft encoder of the same kind on each wheel
    (``encoder``), the wheels ``half_track`` (b, m) either side of the middle."""

    imu: Imu
    encoder: WheelEncoder
    half_track: float
    dropouts: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    stuck: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    outliers: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    full_state = None  # what the simulator asks of a sensor suite: not the true state

    def __post_init__(self) -> None:
        positive("half_track", self.half_track, "m")
        check_fault_channels(self)
        if self.encoder.mount != "motor":
            raise ParameterError("encoder.mount", self.encoder.mount,
                                 "'motor': each wheel's encoder on its motor")

    @property
    def channels(self) -> tuple[str, ...]:
        """The names of the measurement vector's entries."""
        return TURNING_CHANNELS

    @property
    def planar(self) -> SensorSuite:
        """The same IMU and one of the encoders as the two-wheeler's suite (what the tilt
        filters read: the pitch channels and the wheels' mean)."""
        return SensorSuite(imu=self.imu, encoder=self.encoder)

    def check_rate(self, rate: float) -> None:
        """The IMU's bandwidth must fit below the loop's Nyquist frequency."""
        self.planar.check_rate(rate)

    def reset(self, rng: np.random.Generator) -> SensorState:
        """This run's biases and scale errors (a_fwd, a_up, gyro, gyro_z)."""
        axes = self._axes()
        bias = np.array([rng.normal(0.0, a.bias_sigma) for a in axes])
        scale = np.array([1.0 + rng.normal(0.0, a.scale_sigma) for a in axes])
        return SensorState(bias=bias, scale=scale)

    def _dlpf(self, dt: float) -> FloatArray:
        cached = self.__dict__.get("_dlpf_rows")
        if cached is None or cached[0] != dt:
            cached = (dt, dlpf_rows(self._axes(), self.imu, dt))
            object.__setattr__(self, "_dlpf_rows", cached)
        return cached[1]

    def _axes(self) -> tuple:  # type: ignore[type-arg]  # numba-typed tuple of arrays
        imu = self.imu
        return (imu.accel, imu.accel, imu.gyro, imu.gyro)

    def sample(self, t: float, x: FloatArray, xdot: FloatArray, g: float, dt: float,
               rng: np.random.Generator, state: SensorState) -> FloatArray:
        """The measurement at time t of state x with derivative xdot; the biases walk. Per
        tick the generator gives 4 normals for the bias walks, then 4 for the noise."""
        ideal = turning_readings(x, xdot, g, self.imu.height)
        walks, noise = rng.standard_normal(4), rng.standard_normal(4)
        y = np.empty(6)
        root = math.sqrt(dt)
        rows, past = self._dlpf(dt), state.noise
        for i, axis in enumerate(self._axes()):
            state.bias[i] += axis.bias_walk * root * walks[i]
            e = rows[8, i] * noise[i]  # the DLPF's noise (upright.sense.dlpf.innovations)
            x0, x1 = past[0, i], past[1, i]
            n = rows[6, i] * x0 + rows[7, i] * x1 + e
            past[0, i] = rows[0, i] * x0 + rows[1, i] * x1 + rows[4, i] * e
            past[1, i] = rows[2, i] * x0 + rows[3, i] * x1 + rows[5, i] * e
            value = state.scale[i] * ideal[i] + state.bias[i] + n
            value = min(max(value, -axis.full_scale), axis.full_scale - axis.lsb)
            if axis.lsb > 0:
                value = math.floor(value / axis.lsb + 0.5) * axis.lsb
            y[i] = value
        step, r, b = self.encoder.radians_per_count, self.encoder.wheel_radius, self.half_track
        for j, side in ((4, -1.0), (5, 1.0)):
            reading = (x[0] + side * b * x[4]) / r + x[2]
            y[j] = math.floor(reading / step + 0.5) * step
        if self.dropouts or self.stuck or self.outliers:
            y = inject_faults(self, t, y, state.last)
            state.last = y.copy()
        return y


Sensors = SensorSuite | TurningSensors
"""What a simulated robot may measure: the two-wheeler's suite, or the turning robot's."""
