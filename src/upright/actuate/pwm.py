"""The last arrow of the seed's loop, u → PWM.

:class:`PwmMapper` wraps a torque controller: it tells it the torque the motors can give at the
wheels' present speed (the saturation it must respect, e.g. for anti-windup), and turns its
torque command into a duty by inverting the motor model — friction, back-EMF feed-forward from
the estimated wheel speed, the measured battery voltage, the PWM deadband — then clips to
[−1, 1]. :func:`duty_model` is the robot's linear model with the duty as its input (the back-EMF
becomes damping), for designing on the real input.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from upright._checks import FloatArray, positive
from upright.actuate.motors import DCMotor, motor_torque
from upright.errors import ParameterError
from upright.interfaces import Bounds, Controller, LinearModel
from upright.plants.diffdrive import wheel_speeds

__all__ = ["PwmMapper", "duty_model", "pwm_duty"]


def pwm_duty(mp: Any, torque: float, speed: float) -> float:
    """The duty that gives ``torque`` (N·m, all motors) at output speed ω (rad/s), clipped to
    [−1, 1]: friction to overcome, current through the winding, back-EMF feed-forward, the
    deadband stepped over. mp = [n, R, K, η, τ_c, current limit, deadband, V, 0, wheel radius]
    (its first nine are :func:`~upright.actuate.motors.motor_torque`'s q). Plain float code:
    :class:`PwmMapper` runs it and the compiled engine compiles it."""
    n, R, K, eta, tc, db, V = mp[0], mp[1], mp[2], mp[3], mp[4], mp[6], mp[7]
    per_motor = torque / n
    direction = math.copysign(1.0, speed) if speed != 0.0 else math.copysign(1.0, per_motor)
    if per_motor != 0.0 or speed != 0.0:
        per_motor += tc * direction  # friction to overcome
    current = per_motor / (eta * K)
    volts = R * current + K * speed  # back-EMF feed-forward
    d = volts / V
    if 0.0 < abs(d) < db:
        d = math.copysign(db, d)  # past the deadband
    d = -1.0 if d < -1.0 else d
    return 1.0 if d > 1.0 else d


class PwmMapper:
    """Torque command (N·m, all motors) → PWM duty, the inverse of :class:`DCMotor`.

    Parameters
    ----------
    inner : Controller
        Commands the wheels' total torque.
    motor : DCMotor
        The motors' model (n identical ones).
    battery_voltage : float
        The measured battery voltage (V); :meth:`measure` updates it.
    wheel_radius : float
        r (m): the wheels turn at ẋ/r + θ̇ relative to the body.
    motors : int
        n.
    half_track : float, optional
        b (m), for the turning robot: its controller commands [τ_L, τ_R], each wheel driven by
        n/2 motors at its own speed (v ∓ bψ̇)/r + θ̇, and the duties are [left, right].
    """

    def __init__(self, inner: Controller, motor: DCMotor, battery_voltage: float,
                 wheel_radius: float, motors: int = 2, *, half_track: float | None = None
                 ) -> None:
        self.inner, self.motor = inner, motor
        self.voltage = positive("battery_voltage", battery_voltage, "V")
        self.wheel_radius = positive("wheel_radius", wheel_radius, "m")
        self.motors = motors
        self.half_track = None if half_track is None else positive("half_track", half_track,
                                                                   "m")
        self.saturated = False  # the last command was beyond the torque range
        self._speed = 0.0  # the output speed the last command was mapped at (rad/s)
        self._speeds = np.zeros(2)  # the turning robot's: left and right
        self._mp = self.params()
        self._wheel = [self.motors / 2.0, *self._mp[1:]]  # one wheel's motors

    def params(self) -> list[float]:
        """mp of :func:`pwm_duty` at the present battery reading."""
        m = self.motor
        return [float(self.motors), m.resistance, m.torque_constant, m.efficiency,
                m.friction_torque, m.current_limit, m.deadband, self.voltage, 0.0,
                self.wheel_radius]

    def measure(self, battery_voltage: float) -> None:
        """A new battery-voltage reading (V)."""
        self.voltage = positive("battery_voltage", battery_voltage, "V")
        self._mp[7] = self._wheel[7] = self.voltage

    def reset(self) -> None:
        """Reset the inner controller."""
        self.inner.reset()
        self.saturated = False
        self._speed = 0.0
        self._speeds = np.zeros(2)

    def torque_range(self, speed: float) -> tuple[float, float]:
        """The least and greatest torque (N·m) the motors give at output speed ω (rad/s)."""
        mp = self._mp
        return float(motor_torque(mp, -1.0, speed)), float(motor_torque(mp, 1.0, speed))

    def duty(self, torque: float, speed: float) -> float:
        """The duty that gives ``torque`` at ``speed`` (:func:`pwm_duty`)."""
        return pwm_duty(self._mp, torque, speed)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """The inner controller's torque at the available range (given the reference ``r``,
        if any), as a duty of shape (..., 1)."""
        if self.half_track is not None:
            return self._step_wheels(x_hat, dt, r)
        x = np.asarray(x_hat, dtype=np.float64).reshape(-1, 4)
        if x.shape[0] != 1:
            raise ParameterError("x_hat", x.shape, "one robot (PwmMapper runs per robot)")
        speed = float(x[0, 1] / self.wheel_radius + x[0, 3])
        low, high = self.torque_range(speed)
        inner = Bounds(lower=np.array([low]), upper=np.array([high]))
        command = self.inner.step(x, dt, inner) if r is None else self.inner.step(x, dt, inner, r)
        torque = float(np.asarray(command).reshape(-1)[0])
        self._speed = speed
        if not math.isfinite(torque):
            return np.array([[math.nan]])
        self.saturated = not (low <= torque <= high)
        return np.array([[self.duty(torque, speed)]])

    def _step_wheels(self, x_hat: FloatArray, dt: float, r: FloatArray | None) -> FloatArray:
        """The turning robot: each wheel's torque range at its speed, then its duty."""
        assert self.half_track is not None
        x = np.asarray(x_hat, dtype=np.float64).reshape(-1, 6)
        if x.shape[0] != 1:
            raise ParameterError("x_hat", x.shape, "one robot (PwmMapper runs per robot)")
        speeds = np.array(wheel_speeds(x[0], self.wheel_radius, self.half_track))
        wheel = self._wheel
        low = np.array([motor_torque(wheel, -1.0, w) for w in speeds])
        high = np.array([motor_torque(wheel, 1.0, w) for w in speeds])
        inner = Bounds(lower=low, upper=high)
        command = self.inner.step(x, dt, inner) if r is None else self.inner.step(x, dt, inner, r)
        torques = np.asarray(command, dtype=np.float64).reshape(-1)
        self._speeds = speeds
        if torques.shape != (2,) or not np.all(np.isfinite(torques)):
            return np.full((1, 2), math.nan)
        self.saturated = bool(np.any((torques < low) | (torques > high)))
        return np.array([[pwm_duty(wheel, torques[j], speeds[j]) for j in range(2)]])

    def expected_input(self, duty: Any) -> Any:
        """The torque (N·m) the mapper expects ``duty`` to give (what the estimator is told);
        for the turning robot, each wheel's for its duty [left, right]."""
        if self.half_track is not None:
            d = np.asarray(duty, dtype=np.float64).reshape(2)
            return np.array([motor_torque(self._wheel, float(d[j]), float(self._speeds[j]))
                             for j in range(2)])
        return float(motor_torque(self._mp, duty, self._speed))


def duty_model(robot: Any, motor: DCMotor, battery_voltage: float, motors: int = 2
               ) -> LinearModel:
    """The robot's linear model with the PWM duty as input (friction neglected).

    τ = n η K (V d − K w)/R with w = ẋ/r + θ̇: B_d = B_τ n η K V/R, and the back-EMF adds
    −B_τ n η K²/R (0, 1/r, 0, 1) to A — damping the torque model does not have.
    """
    V = positive("battery_voltage", battery_voltage, "V")
    base: LinearModel = robot.linearize()
    gain = motors * motor.efficiency * motor.torque_constant / motor.resistance
    speed = np.array([[0.0, 1.0 / robot.wheel_radius, 0.0, 1.0]])
    A = base.A - base.B @ speed * gain * motor.torque_constant
    model: LinearModel = base.replace(A=A, B=base.B * gain * V, input_names=("duty",))
    return model
