"""The turning robot's loop at its rate, broken at its duties (both at once, or each wheel's
alone), as a :class:`~upright.robust.margins.Loop`: built as
:func:`upright.robust.loops.sampled_loop` builds the balancing robot's."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from upright._checks import FloatArray
from upright.config.build import DesignConfig
from upright.errors import ConfigError
from upright.robust.loops import _check_linearised, _held, _linear_filter
from upright.robust.margins import Loop

__all__ = ["TURNING_LOOPS", "turning_loop"]


TURNING_LOOPS = ("both", "left", "right")
"""The turning robot's loops, broken at its duties: both wheels' together (one factor on both:
the battery, the motor constant), and each wheel's alone with the other closed
(loop-at-a-time)."""


def turning_loop(config: DesignConfig, estimator: str | None = None,
                 broken: str = "both") -> Loop:
    """The turning robot's loop at the config's rate and delay, broken at the duties of
    ``broken`` ("both": a 2-input loop, closed by w = f u on both; "left" or "right": that
    wheel's, the other's closed), through ``estimator`` on the pitch and the odometry's heading
    (None: the true state). Built as :func:`sampled_loop` is: the plant's exact ZOH with its
    motors' back-EMF damping, the measurements each tick (the accelerometer sees the torque the
    held duties give), the pitch estimator linearised at its steady-state gain (the model-based
    ones) or by central differences of its own tick (the tilt filters), the heading's
    complementary update of the gyro and the wheels, the drive's LQR at rest (u = −K x̂ about a
    held reference), the mapper's duty at the believed battery and the configured delay."""
    assert config.scenario is not None and config.turning
    if broken not in TURNING_LOOPS:
        raise ConfigError(f"margins: broken = {broken!r}: expected one of "
                          f"{', '.join(TURNING_LOOPS)}")
    _check_linearised(estimator)
    rate, n = config.scenario.rate, 6
    dt = 1.0 / rate
    plant, K_d, emf, applied, told = _turning_plant(config)
    which = [0, 1] if broken == "both" else [TURNING_LOOPS.index(broken) - 1]
    mb = len(which)
    filt = (None if estimator is None
            else _turning_filter(config, estimator, config.sensors(default=True), dt, applied,
                                 emf))
    nz = 0 if filt is None else filt.F_z.shape[0]
    delay = config.delay_ticks
    Phi, late = _held(plant, dt)

    def build(latency: float) -> Loop:
        whole, G_late, G_early = late(latency)
        nh = whole + 1  # the broken inputs' history: w_{k−1} … w_{k−whole−1}
        # ψ̂, ψ̇̂ and the gyro's z bias; the pitch filter's told total torque; the duties
        # applied over the last period
        nhead, nb, nl = (3, 1, 2) if filt is not None else (0, 0, 0)
        sizes = [n, nh * mb, nz, nhead, nb, 2 * delay, nl]
        offsets = np.cumsum([0, *sizes])
        N = int(offsets[-1])

        def parts(s: FloatArray) -> list[FloatArray]:
            return [s[offsets[i]:offsets[i + 1]] for i in range(len(sizes))]

        def rows(hist: FloatArray, slot: int) -> FloatArray:
            return hist[slot * mb:(slot + 1) * mb]

        def full(inputs: FloatArray, closed: FloatArray) -> FloatArray:
            """The two wheels' duties: the broken ones' ``inputs``, the others' ``closed``."""
            out = closed.copy()
            for i, j in enumerate(which):
                out[j] = inputs[i]
            return out

        def step(s: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
            x, hist, z, head, told_b, queue, last = parts(s)
            M = s.shape[1]
            # the duties held now and over the last period (the measurements see the last)
            held = queue[2 * (delay - 1):2 * delay] if delay >= 1 else None
            if filt is None:
                x_hat = x
                z_next, head_next = z, head
            else:
                x_hat, z_next, head_next = _estimate(filt, x, z, head, told_b, last)
            command = -(K_d @ x_hat)  # (2, M) duties
            if held is None:
                held = command
            queue_next = (np.vstack([command, queue[:-2]]) if delay >= 1 else queue)
            told_next = (told * held.sum(axis=0, keepdims=True) if nb else told_b)
            now = w.reshape(mb, -1) if whole == 0 else rows(hist, whole - 1)
            if now.shape[1] != M:
                now = np.broadcast_to(now, (mb, M))
            applied_now = full(now, held)
            applied_before = full(rows(hist, whole), held)
            x_next = Phi @ x + G_late @ applied_now + G_early @ applied_before
            w_col = np.broadcast_to(w.reshape(mb, -1), (mb, M))
            hist_next = np.vstack([w_col, hist[:-mb]]) if nh * mb else hist
            last_next = applied_now if nl else last
            out = np.vstack([x_next, hist_next, z_next, head_next, told_next, queue_next,
                             last_next])
            return out, held[which]

        A, C = step(np.eye(N), np.zeros((mb, N)))
        B = np.column_stack([step(np.zeros((N, 1)), e.reshape(mb, 1))[0][:, 0]
                             for e in np.eye(mb)])
        C = C.reshape(mb, -1)
        label = "both wheels" if broken == "both" else f"the {broken} wheel"
        name = (f"LQR at {rate:g} Hz, {label}" if filt is None
                else f"LQR + {estimator} at {rate:g} Hz, {label}")
        return Loop(A, B, C, dt, name, latency=build)

    return build(0.0)


class _Filter(NamedTuple):
    """What the turning loop's estimate is made of: the torque a duty applies and the
    back-EMF's per state, the pitch channels' model, the pitch filter linearised, the wheel
    radius, half the track, the period and the heading's time constants."""

    applied: float
    emf: FloatArray
    Cp: FloatArray
    Dp: FloatArray
    F_z: FloatArray
    F_y: FloatArray
    F_b: FloatArray
    r: float
    b: float
    dt: float
    tau_h: float
    tau_b: float


def _estimate(f: _Filter, x: FloatArray, z: FloatArray, head: FloatArray, told_b: FloatArray,
              last: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One tick of the turning robot's estimate on many states at once: the pitch filter on
    the accelerometer, the gyro and the wheels' mean angle, the heading's complementary update
    of the yaw gyro and the wheels; x̂ and the filters' next states."""
    r, b, dt = f.r, f.b, f.dt
    torque = f.applied * last + f.emf @ x  # each wheel's, over the last period
    total = torque.sum(axis=0, keepdims=True)
    accel = f.Cp[:2] @ x[:4] + f.Dp[:2] @ total
    enc_l = (x[0:1] - b * x[4:5]) / r + x[2:3]
    enc_r = (x[0:1] + b * x[4:5]) / r + x[2:3]
    y_p = np.vstack([accel, x[3:4], 0.5 * (enc_l + enc_r)])  # the pitch gyro is θ̇
    z_next = f.F_z @ z + f.F_y @ y_p + f.F_b @ told_b
    wheels = r * (enc_r - enc_l) / (2.0 * b)
    psi, bias = head[0:1], head[2:3]
    rate = x[5:6] - bias  # the yaw gyro less its bias
    prior = psi + rate * dt
    error = wheels - prior
    head_next = np.vstack([prior + dt / f.tau_h * error, rate,
                           bias - dt / (f.tau_h * f.tau_b) * error])
    return np.vstack([z_next[:4], head_next[0:1], head_next[1:2]]), z_next, head_next


def _turning_plant(config: DesignConfig) -> tuple[Any, FloatArray, FloatArray, float, float]:
    """The turning robot's plant with its input the duties (its motors' back-EMF damping in
    it), the LQR's gain on the duties at the believed battery, each wheel's back-EMF torque
    per state, and the torque a duty applies and the one the estimator is told it does."""
    from upright.actuate.pwm import damped_model, damping, torque_per_volt

    robot = config.robot
    r, b = robot.wheel_radius, robot.half_track
    K = np.asarray(config.lqr().K, dtype=np.float64)  # (2, 6) on the damped model
    d = config.drive
    if d is None:
        return robot.linearize(), K, np.zeros((2, 6)), 1.0, 1.0
    C_w = np.array([[0.0, 1.0 / r, 0.0, 1.0, 0.0, -b / r],
                    [0.0, 1.0 / r, 0.0, 1.0, 0.0, b / r]])  # each wheel's speed
    m = d.motor
    beta = torque_per_volt(m, d.motors / 2.0)  # a wheel's motors
    V, believed = d.battery.open_circuit, d.battery_voltage()
    plant = damped_model(robot, m, d.motors)
    plant = plant.replace(B=np.asarray(plant.B, float) * beta * V)  # duty in
    emf = -damping(m, d.motors) / 2.0 * C_w  # each wheel's back-EMF torque, per state
    return plant, K / (beta * believed), emf, beta * V, beta * believed


def _turning_filter(config: DesignConfig, estimator: str, suite: Any, dt: float,
                    applied: float, emf: FloatArray) -> _Filter:
    """The turning loop's estimate (:class:`_Filter`): the pitch channels' model (C, D on the
    planar state and the total torque), the pitch filter linearised (z' = F_z z + F_y y +
    F_b u), and the heading's time constants; ``applied`` and ``emf`` the plant's."""
    from upright.estimate.kalman import LinearFilterModel

    assert config.scenario is not None
    odometry = config.estimator(estimator, suite, config.scenario.rate)
    planar = suite.planar  # TurningSensors
    true = LinearFilterModel.from_robot(config.robot.planar, planar, dt)
    F_z, F_y, F_b = _linear_filter(config, estimator, odometry.tilt, true.y0, dt)
    robot = config.robot
    return _Filter(applied, emf, true.C[:, :4], true.D, F_z, F_y, F_b, robot.wheel_radius,
                   robot.half_track, dt, odometry.tau_heading, odometry.tau_bias)
