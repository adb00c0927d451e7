"""The bench experiments of issue 14, simulated: what the robot's own sensors log while it
swings from its clamped wheels, or spins its wheels in the air.

These are the hidden truth the identifier is tested against, so they integrate the plant's
own parameters with fine RK4 steps and the real sensor and motor models, and share no code
with :mod:`upright.identify`:

- **swing**: the whole robot hung by its axle (a thread loop round each hub), let go from
  ``angle`` (rad from hanging straight down). The gearbox's friction holds the wheels to the
  body, so body, wheels and rotors swing as one: J θ̈ = g M sin θ − c_p θ̇ − T_p sgn θ̇ with
  J = I + m l² + J_w + n J_m (+ Δm d²) and M = m l (+ Δm d) — a point mass ``added_mass`` (kg)
  clamped ``added_distance`` (m) from the axle along the body, below it when hanging — and
  the hang's own friction (viscous c_p, Coulomb T_p). It sticks where gravity cannot beat
  the friction.
- **wheels off**: the body held still, upright, the wheels free in the air, driven by a duty
  script. (J_w + n J_m N²) ψ̈ = τ_motor(duty, ψ̇) − c ψ̇ with the motors on the battery, its sag,
  current limit and deadband (:func:`~upright.actuate.motors.motor_torque`). The battery is
  logged as a divider on its terminals reads it, with the sag.

Each returns the log as columns by name, in the documented CSV's units (:mod:`upright.identify.
logs`): t, the IMU's channels, encoder (rad: the wheels relative to the body, quantised), and for
the wheels duty and battery (V).
"""

from __future__ import annotations

import math

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._checks import FloatArray
from upright.actuate.motors import Battery, DCMotor, motor_torque
from upright.plants.integrate import _motor_torque
from upright.plants.wheeled import WheeledRobot
from upright.sense.sensors import SensorSuite

__all__ = ["quasistatic_and_dynamic", "simulate_swing", "simulate_wheels_off"]

SUBSTEPS = 10  # RK4 steps a sample: the truth is integrated finer than it is logged (h = dt/10)


def simulate_swing(robot: WheeledRobot, sensors: SensorSuite, *, rate: float, seconds: float,
                   angle: float, rng: np.random.Generator, added_mass: float = 0.0,
                   added_distance: float = 0.0, pivot_viscous: float = 0.0,
                   pivot_coulomb: float = 0.0, hold: float = 0.5) -> dict[str, FloatArray]:
    """The log of a free swing: held still at ``angle`` (rad from hanging straight down) for
    ``hold`` s, then let go."""
    p = robot.kernel_params
    m, l, g = p[0], p[1], p[2]
    assert robot.wheel_inertia is not None
    J = (robot.I + m * l * l + robot.wheel_inertia + robot.motors * robot.rotor_inertia
         + added_mass * added_distance**2)
    moment = m * l + added_mass * added_distance  # the mass moment about the axle
    swing = np.array([J, g * moment, pivot_viscous, pivot_coulomb])

    n = round(seconds * rate)
    dt = 1.0 / rate
    theta0 = math.pi - angle
    theta, omega, moving = theta0, 0.0, False
    state = sensors.reset(rng)
    columns: dict[str, list[float]] = {name: [] for name in ("t", *sensors.channels)}
    r = robot.wheel_radius
    for k in range(n):
        t = k * dt
        if not moving and t >= hold and abs(swing[1] * math.sin(theta)) > pivot_coulomb:
            moving = True
        thdd = _swing_accel(swing, theta, omega) if moving else 0.0
        # the axle still; the wheels turn with the body, so the encoders (x/r + θ) stand still
        x = np.array([-r * (theta - theta0), 0.0, theta, omega])
        y = sensors.sample(t, x, np.array([0.0, 0.0, omega, thdd]), g, dt, rng, state)
        columns["t"].append(t)
        for name, value in zip(sensors.channels, y, strict=True):
            columns[name].append(float(value))
        if moving:
            theta, omega, moving = _swing_advance(swing, theta, omega, dt, SUBSTEPS)
    return {name: np.array(values) for name, values in columns.items()}


def quasistatic_and_dynamic(peak: float = 0.6, ramp: float = 0.05, step: float = 0.4,
                            rest: float = 1.0, hold: float = 2.0) -> list[tuple[float, float]]:
    """SysId's wheels-off script as (time, duty) corners, linear between them: a slow ramp to
    ±``peak`` at ``ramp`` duty/s and back (quasistatic), then steps of ±``step`` for ``hold``
    s (dynamic), with ``rest`` s at zero between them."""
    corners: list[tuple[float, float]] = [(0.0, 0.0), (rest, 0.0)]
    t = rest
    for sign in (1.0, -1.0):
        t += peak / ramp
        corners.append((t, sign * peak))
        t += peak / ramp
        corners.append((t, 0.0))
        t += rest
        corners.append((t, 0.0))
    for level in (step, -step, step / 2, -step / 2):
        corners += [(t + 1e-9, level), (t + hold, level), (t + hold + 1e-9, 0.0)]
        t += hold + rest
        corners.append((t, 0.0))
    return corners


def simulate_wheels_off(robot: WheeledRobot, motor: DCMotor, battery: Battery,
                        sensors: SensorSuite, *, rate: float,
                        script: list[tuple[float, float]], rng: np.random.Generator,
                        latency: float = 0.0, pwm_levels: int = 0) -> dict[str, FloatArray]:
    """The log of the wheels driven in the air by ``script`` (time, duty) corners: the duty is
    held each sample (the PWM's zero-order hold), the wheels integrate under it. A sample's
    duty reaches the PWM ``latency`` s after the encoder is read (the last one drives until
    then), quantised to ``pwm_levels`` steps (an Arduino's analogWrite: 255; 0: exact); the
    log holds the duty the PWM applied, as the exported sketch logs it."""
    p = robot.kernel_params
    c = p[8]
    n = robot.motors
    assert robot.wheel_inertia is not None
    J = robot.wheel_inertia + robot.reflected_inertia
    q = np.array([n, motor.resistance, motor.torque_constant, motor.efficiency,
                  motor.friction_torque, motor.current_limit, motor.deadband,
                  battery.open_circuit, battery.internal_resistance])
    times, duties = np.array([c_[0] for c_ in script]), np.array([c_[1] for c_ in script])
    dt = 1.0 / rate
    samples = int(times[-1] * rate) + 1
    psi, speed = 0.0, 0.0
    state = sensors.reset(rng)
    columns: dict[str, list[float]] = {name: [] for name in ("t", "duty", "battery",
                                                             *sensors.channels)}
    if not 0.0 <= latency < dt:
        raise ValueError(f"latency = {latency}: expected at least 0 and below the period {dt}")
    before = 0.0
    for k in range(samples):
        t = k * dt
        duty = float(np.interp(t, times, duties))
        if pwm_levels:
            duty = math.copysign(round(abs(duty) * pwm_levels) / pwm_levels, duty)

        # the encoder reads x/r + θ: the wheels' angle ψ with the body still at θ = 0
        wheels = np.array([psi * robot.wheel_radius, speed * robot.wheel_radius, 0.0, 0.0])
        y = sensors.sample(t, wheels, np.zeros(4), p[2], dt, rng, state)
        columns["t"].append(t)
        columns["duty"].append(duty)
        columns["battery"].append(_terminal(q, duty, speed))
        for name, value in zip(sensors.channels, y, strict=True):
            columns[name].append(float(value))
        if latency > 0.0 and (speed != 0.0 or motor_torque(q, before, 0.0) != 0.0):
            psi, speed = _wheels_advance(q, c, J, before, psi, speed, latency, 2)
        if speed != 0.0 or motor_torque(q, duty, 0.0) != 0.0:
            psi, speed = _wheels_advance(q, c, J, duty, psi, speed, dt - latency, SUBSTEPS)
        before = duty
    return {name: np.array(values) for name, values in columns.items()}


def _terminal(q: FloatArray, duty: float, speed: float) -> float:
    """The battery's terminal voltage while n motors draw their PWM-averaged current."""
    n, R, K, Voc, Rb, db = q[0], q[1], q[2], q[7], q[8], q[6]
    d = 0.0 if abs(duty) < db else min(max(duty, -1.0), 1.0)
    i = (d * Voc - K * speed) / (R + n * Rb * d * d)
    i = min(max(i, -q[5]), q[5])
    return float(Voc - n * Rb * d * i)


@numba.njit(cache=True)
def _swing_accel(s: FloatArray, theta: float, omega: float) -> float:
    """θ̈ of the hung robot; s = [J, g M, c_p, T_p]. From rest the friction opposes what would
    move it, up to its limit."""
    drive = s[1] * math.sin(theta) - s[2] * omega
    if omega == 0.0:
        left = abs(drive) - s[3]
        return float(math.copysign(left if left > 0.0 else 0.0, drive) / s[0])
    return float((drive - math.copysign(s[3], omega)) / s[0])


@numba.njit(cache=True)
def _swing_advance(s: FloatArray, theta: float, omega: float, dt: float, substeps: int
                   ) -> tuple[float, float, bool]:
    """``substeps`` RK4 steps over dt; a rate that changes sign where the friction holds
    stops there. Returns θ, θ̇ and whether it still moves."""
    h = dt / substeps
    for _ in range(substeps):
        k1a, k1b = omega, _swing_accel(s, theta, omega)
        k2a = omega + 0.5 * h * k1b
        k2b = _swing_accel(s, theta + 0.5 * h * k1a, k2a)
        k3a = omega + 0.5 * h * k2b
        k3b = _swing_accel(s, theta + 0.5 * h * k2a, k3a)
        k4a = omega + h * k3b
        k4b = _swing_accel(s, theta + h * k3a, k4a)
        new = omega + h * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) / 6.0
        theta += h * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) / 6.0
        if omega != 0.0 and new * omega < 0.0 and abs(s[1] * math.sin(theta)) <= s[3]:
            return theta, 0.0, False
        omega = new
    return theta, omega, True


@numba.njit(cache=True)
def _wheels_accel(q: FloatArray, c: float, J: float, duty: float, w: float) -> float:
    return (_motor_torque(q, duty, w) - c * w) / J


@numba.njit(cache=True)
def _wheels_advance(q: FloatArray, c: float, J: float, duty: float, psi: float, w: float,
                    dt: float, substeps: int) -> tuple[float, float]:
    """``substeps`` RK4 steps of the wheels in the air over dt at this duty; a speed that
    changes sign where the motors cannot beat their friction stops there."""
    h = dt / substeps
    for _ in range(substeps):
        k1a, k1b = w, _wheels_accel(q, c, J, duty, w)
        k2a = w + 0.5 * h * k1b
        k2b = _wheels_accel(q, c, J, duty, k2a)
        k3a = w + 0.5 * h * k2b
        k3b = _wheels_accel(q, c, J, duty, k3a)
        k4a = w + h * k3b
        k4b = _wheels_accel(q, c, J, duty, k4a)
        new = w + h * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) / 6.0
        psi += h * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) / 6.0
        if w != 0.0 and new * w < 0.0 and _motor_torque(q, duty, 0.0) == 0.0:
            return psi, 0.0
        w = new
    return psi, w
