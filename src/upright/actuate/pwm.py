"""The last arrow of the seed's loop, u → PWM.

Designed on what the controller commands (DESIGN.md): with DC motors on PWM the controller's
output is a duty, and the motors' back-EMF damping, n η K²/R at the wheels, is part of the
plant it drives. :func:`damped_model` is that plant, its input written as the wheels' torque at
standstill, u = β V d (β = n η K/R; N·m, so the LQR's R and the PID gains keep their torque
meaning); :func:`duty_model` the same with the duty itself as input.

:class:`PwmMapper` wraps a controller designed on it: it turns the command u into the duty
d = u/(β V) at the battery voltage the robot believes (measured, or the configured constant),
adds the Coulomb friction to overcome and steps over the PWM deadband, then clips to [−1, 1].
It does *not* cancel the back-EMF: a feed-forward built from an estimated wheel speed would
remove the one speed feedback that needs no sensor and has no lag, and leave a loop whose
margins hang on knowing the battery and the motor constant exactly (measured on the hobby
preset: 0.952–1.28 in gain and 4.3° of phase, against 0.41–21.6× and 63° designed on the duty,
docs/robust.md).
The friction's direction is the wheels' when they turn faster than :data:`FRICTION_SPEED`, and
the command's below it: near standstill the estimated speed's sign is noise and lag, and a
compensation taken from it cancels the balance command while the wheels stick.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.actuate.kinematics import wheel_speeds
from upright.actuate.motors import DCMotor
from upright.errors import ParameterError
from upright.interfaces import Bounds, Controller, LinearModel

__all__ = ["FRICTION_SPEED", "PwmMapper", "believed_command", "command_range", "damped_model",
           "damping", "design_model", "duty_model", "pwm_duty"]

FRICTION_SPEED = 2.0
"""rad/s at the motors' output: below it the friction compensation takes the command's
direction, above it the wheels'. It sits above what the estimated wheel speed's noise and lag
reach while the robot balances in place (a 20 ms speed filter and the tilt estimate inside x̂
give errors of 0.05–0.15 rad/s on the hobby robot: the review's trace) and well below the
speeds of driving (0.15 m/s is 3.75 rad/s on 4 cm wheels)."""


def pwm_duty(mp: Any, torque: float, speed: float) -> float:
    """The duty for the command ``torque`` (N·m of all motors at standstill, u = β V d) at
    output speed ω (rad/s), clipped to [−1, 1]: the Coulomb friction to overcome (its direction
    the wheels' above mp[10] rad/s, the command's below), the current through the winding, the
    deadband stepped over; the back-EMF is left to the plant (the design has it as damping).
    mp = [n, R, K, η, τ_c, current limit, deadband, V, 0, wheel radius, friction speed] (its
    first nine are :func:`~upright.actuate.motors.motor_torque`'s q). Plain float code:
    :class:`PwmMapper` runs it and the compiled engine compiles it."""
    n, R, K, eta, tc, db, V = mp[0], mp[1], mp[2], mp[3], mp[4], mp[6], mp[7]
    per_motor = torque / n
    if per_motor != 0.0:  # friction to overcome: the wheels' direction at speed, else the
        if speed > mp[10]:  # command's (written out: numba compiles this whole)
            per_motor += tc
        elif speed < -mp[10]:
            per_motor -= tc
        else:
            per_motor += math.copysign(tc, per_motor)
    d = R * per_motor / (eta * K * V)
    if 0.0 < abs(d) < db:
        d = math.copysign(db, d)  # past the deadband
    d = -1.0 if d < -1.0 else d
    return 1.0 if d > 1.0 else d


def believed_command(mp: Any, duty: float, speed: float) -> float:
    """The command (N·m at standstill) the estimator is told the held ``duty`` carried out, at
    the output speed ω the mapper mapped it at: the torque the motor model gives
    (:func:`~upright.actuate.motors.motor_torque`, no battery sag), its friction in the
    direction the mapper compensated it (the wheels' above mp[10] rad/s, the duty's below),
    plus the back-EMF damping c ω the estimator's own model takes off (the filters are built
    on the robot with that damping, as the controller is designed on it). Within range it is
    the command itself, β V d less the friction overcome: it does not hang on the estimated
    speed. (Told the motor's torque at the estimated speed, a model-based filter would feed
    its own speed error back into its prediction, and a friction taken from that speed's sign
    flips by 2 n τ_c whenever the estimate crosses zero: the EKF rocked the robot ±8°.) Plain
    float code, as :func:`pwm_duty`."""
    n, R, K, eta, tc, ilim, db, V = mp[0], mp[1], mp[2], mp[3], mp[4], mp[5], mp[6], mp[7]
    d = -1.0 if duty < -1.0 else (1.0 if duty > 1.0 else duty)
    if abs(d) < db:
        d = 0.0
    i = (d * V - K * speed) / R
    i = -ilim if i < -ilim else (ilim if i > ilim else i)
    torque = eta * K * (i + K * speed / R)  # the motor's torque and the damping c ω
    if speed > mp[10]:
        torque -= tc
    elif speed < -mp[10]:
        torque += tc
    elif d != 0.0:
        torque -= math.copysign(tc, d)
    return float(n * torque)


def command_range(mp: Any, speed: float) -> tuple[float, float]:
    """The least and greatest command (N·m at standstill) whose duty :func:`pwm_duty` does not
    clip, at output speed ω: ∓β V less the friction compensation the mapper adds there."""
    n, R, K, eta, tc, V = mp[0], mp[1], mp[2], mp[3], mp[4], mp[7]
    full = eta * K * V / R  # one motor's torque at standstill and full duty
    high_dir = -1.0 if speed < -mp[10] else 1.0
    low_dir = 1.0 if speed > mp[10] else -1.0
    return n * (-full - tc * low_dir), n * (full - tc * high_dir)


class PwmMapper:
    """The command u (N·m of all motors at standstill, u = β V d) → PWM duty d.

    The inner controller is designed on :func:`damped_model`: the motors' back-EMF damping is
    in the plant, and the mapper does not cancel it. d = (u + friction)/(β V) at the battery
    voltage the robot believes, stepped over the deadband and clipped to [−1, 1]
    (:func:`pwm_duty`); the inner controller is given the range of u that is not clipped
    (:func:`command_range`), for its anti-windup.

    Parameters
    ----------
    inner : Controller
        Commands the wheels' total torque at standstill (designed on :func:`damped_model`).
    motor : DCMotor
        The motors' model (n identical ones).
    battery_voltage : float
        The battery voltage the robot believes (V): a monitor's first reading, or the
        configured constant when it has none; :meth:`measure` updates it.
    wheel_radius : float
        r (m): the wheels turn at ẋ/r + θ̇ relative to the body.
    motors : int
        n.
    half_track : float, optional
        b (m), for the turning robot: its controller commands [u_L, u_R], each wheel driven by
        n/2 motors at its own speed (v ∓ bψ̇)/r + θ̇, and the duties are [left, right].
    friction_speed : float
        ω₀ (rad/s at the output): the friction compensation's direction is the command's
        below it (:data:`FRICTION_SPEED`).
    """

    def __init__(self, inner: Controller, motor: DCMotor, battery_voltage: float,
                 wheel_radius: float, motors: int = 2, *, half_track: float | None = None,
                 friction_speed: float = FRICTION_SPEED) -> None:
        self.inner, self.motor = inner, motor
        self.voltage = positive("battery_voltage", battery_voltage, "V")
        self.wheel_radius = positive("wheel_radius", wheel_radius, "m")
        self.motors = motors
        self.half_track = None if half_track is None else positive("half_track", half_track,
                                                                   "m")
        self.friction_speed = nonnegative("friction_speed", friction_speed, "rad/s")
        self.saturated = False  # the last command was beyond the duty's range
        self._speed = 0.0  # the output speed the last command was mapped at (rad/s)
        self._speeds = np.zeros(2)  # the turning robot's: left and right
        self._mp = self.params()
        self._wheel = [self.motors / 2.0, *self._mp[1:]]  # one wheel's motors

    def restore(self, speed: float, saturated: bool) -> None:
        """Take up where a compiled engine left the mapper: its last speed and saturation."""
        self._speed, self.saturated = float(speed), bool(saturated)

    def params(self) -> list[float]:
        """mp of :func:`pwm_duty` at the present battery reading."""
        m = self.motor
        return [float(self.motors), m.resistance, m.torque_constant, m.efficiency,
                m.friction_torque, m.current_limit, m.deadband, self.voltage, 0.0,
                self.wheel_radius, self.friction_speed]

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
        """The least and greatest command (N·m at standstill) that is not clipped at output
        speed ω (rad/s) (:func:`command_range`)."""
        low, high = command_range(self._mp, speed)
        return float(low), float(high)

    def duty(self, torque: float, speed: float) -> float:
        """The duty for the command ``torque`` at ``speed`` (:func:`pwm_duty`)."""
        return pwm_duty(self._mp, torque, speed)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """The inner controller's command within the duty's range (given the reference
        ``r``, if any), as a duty of shape (..., 1)."""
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
        """The turning robot: each wheel's command range at its speed, then its duty."""
        assert self.half_track is not None
        x = np.asarray(x_hat, dtype=np.float64).reshape(-1, 6)
        if x.shape[0] != 1:
            raise ParameterError("x_hat", x.shape, "one robot (PwmMapper runs per robot)")
        speeds = np.array(wheel_speeds(x[0], self.wheel_radius, self.half_track))
        wheel = self._wheel
        ranges = [command_range(wheel, float(w)) for w in speeds]
        low = np.array([lo for lo, _ in ranges])
        high = np.array([hi for _, hi in ranges])
        inner = Bounds(lower=low, upper=high)
        command = self.inner.step(x, dt, inner) if r is None else self.inner.step(x, dt, inner, r)
        torques = np.asarray(command, dtype=np.float64).reshape(-1)
        self._speeds = speeds
        if torques.shape != (2,) or not np.all(np.isfinite(torques)):
            return np.full((1, 2), math.nan)
        self.saturated = bool(np.any((torques < low) | (torques > high)))
        return np.array([[pwm_duty(wheel, torques[j], speeds[j]) for j in range(2)]])

    def expected_input(self, duty: Any) -> Any:
        """The command (N·m at standstill) the estimator is told ``duty`` carried out
        (:func:`believed_command`); for the turning robot, each wheel's for its duty
        [left, right]."""
        if self.half_track is not None:
            d = np.asarray(duty, dtype=np.float64).reshape(2)
            return np.array([believed_command(self._wheel, float(d[j]), float(self._speeds[j]))
                             for j in range(2)])
        return float(believed_command(self._mp, float(np.asarray(duty).reshape(-1)[0]),
                                     self._speed))


def damping(motor: DCMotor, motors: int = 2) -> float:
    """c = n η K²/R (N·m·s/rad): the back-EMF's viscous damping on the wheels' speed relative to
    the body, at any duty (the torque is β (V d − K ω) with β = n η K/R)."""
    return motors * motor.efficiency * motor.torque_constant ** 2 / motor.resistance


def torque_per_volt(motor: DCMotor, motors: float = 2) -> float:
    """β = n η K/R (N·m/V): the wheels' torque per volt across ``motors`` motors at standstill
    (the torque is β (V d − K ω))."""
    return motors * motor.efficiency * motor.torque_constant / motor.resistance


def damped_model(robot: Any, motor: DCMotor, motors: int = 2) -> LinearModel:
    """The plant the controller drives through :class:`PwmMapper`, its input the wheels'
    torque at standstill u = β V d (N·m): the torque model with the back-EMF's damping
    c (ẋ/r + θ̇) taken off (:func:`damping`; friction neglected). For the turning robot (a
    ``half_track``), each wheel's n/2 motors damp its own speed (v ∓ bψ̇)/r + θ̇ and its
    input is its own torque."""
    base: LinearModel = robot.linearize()
    r = robot.wheel_radius
    A = np.array(base.A, dtype=np.float64)
    B = np.asarray(base.B, dtype=np.float64)
    if B.shape[1] == 2:  # the turning robot: x = [x, v, θ, θ̇, ψ, ψ̇], u = [u_L, u_R]
        c = damping(motor, 1) * motors / 2.0
        b = robot.half_track
        for j, sign in ((0, -1.0), (1, 1.0)):
            C_w = np.array([[0.0, 1.0 / r, 0.0, 1.0, 0.0, sign * b / r]])
            A = A - c * B[:, j:j + 1] @ C_w
    else:
        C_w = np.array([[0.0, 1.0 / r, 0.0, 1.0]])
        A = A - damping(motor, motors) * B @ C_w
    model: LinearModel = base.replace(A=A)
    return model


def design_model(robot: Any, drive: Any = None) -> LinearModel:
    """The plant a controller of ``robot`` is designed on: its linearisation upright, and
    driven by a :class:`~upright.actuate.motors.MotorDrive` ``drive`` the motors' back-EMF
    damping in it (:func:`damped_model`)."""
    if drive is None:
        model: LinearModel = robot.linearize()
        return model
    return damped_model(robot, drive.motor, drive.motors)


def duty_model(robot: Any, motor: DCMotor, battery_voltage: float, motors: int = 2
               ) -> LinearModel:
    """The robot's linear model with the PWM duty as input (friction neglected).

    τ = n η K (V d − K w)/R with w = ẋ/r + θ̇: B_d = B_τ n η K V/R, and the back-EMF adds
    −B_τ n η K²/R (0, 1/r, 0, 1) to A — damping the torque model does not have.
    """
    V = positive("battery_voltage", battery_voltage, "V")
    damped = damped_model(robot, motor, motors)
    model: LinearModel = damped.replace(B=damped.B * torque_per_volt(motor, motors) * V,
                                        input_names=("duty",))
    return model
