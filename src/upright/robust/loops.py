"""A config's loop, broken at the plant input, as a :class:`~upright.robust.margins.Loop`.

- :func:`ideal_loop`: the continuous LQR, L(s) = K (sI − A)⁻¹ B (the textbook's loop, with its
  guaranteed margins: gain from ½ to ∞, phase at least 60°).
- :func:`sampled_loop`: the loop the robot runs, at the loop rate: the plant's linear model
  held over each period (zero-order hold, exact), the measurements it gives each tick (the
  accelerometer sees the input held over the last period), the estimator as designed — its
  linearisation at upright with its steady-state gain —, the LQR's gains (designed on the
  plant with the motors' back-EMF damping), the PWM mapper's duty at the battery voltage the
  robot believes (motors; no feed-forward of the speed), the configured delay (the estimator
  is told the command the motors hold), and the input the estimator is told. With motors the
  plant's input is the duty, at the battery the robot has: a gain there is the battery's
  voltage (or the motor constant) off by that factor.
- :func:`~upright.robust.turning.turning_loop` (its own module): the robot that turns,
  broken at both wheels' duties at once or at each alone.

The perturbation f multiplies what reaches the plant, not what the estimator is told — that
is Doyle's LQG loop, whose margins no theorem guarantees. ``latency(τ)`` rebuilds the loop
with the plant's input arriving τ later (exactly: within a period the plant sees the previous
command for the fraction of τ beyond whole periods).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from upright._checks import FloatArray
from upright.config.build import DesignConfig
from upright.config.estimators import names
from upright.control.design import zero_order_hold
from upright.errors import ConfigError, DesignError
from upright.robust.margins import Loop
from upright.sense.sensors import SensorSuite

__all__ = ["ideal_loop", "loop_margins", "sampled_loop"]


def _gain(config: DesignConfig) -> FloatArray:
    if config.turning:
        raise ConfigError("margins: the robot that turns has two inputs; margins are the "
                          "two-wheeler's and the pendulum's (one input)")
    return np.asarray(config.lqr().K, dtype=np.float64)


def ideal_loop(config: DesignConfig) -> Loop:
    """The continuous LQR state feedback on the plant it is designed on (the robot's force or
    torque input; with motors, the torque at standstill u = β V d, the back-EMF's damping in
    the plant: the same loop as on the duty, scaled)."""
    model = config.model
    K = _gain(config)
    return Loop(np.asarray(model.A, float), np.asarray(model.B, float), -K, None,
                "LQR, continuous")


def _jacobians(model: Any, dt: float) -> tuple[FloatArray, ...]:
    """(F, G, H, D, F_cov) of a filter model at z = 0, u = 0: f's and h's derivatives (central
    differences; exact for the linear model) and the F its covariance propagates with."""
    nz = 6
    z0 = np.zeros(nz)
    eps = 1e-6
    F = np.zeros((nz, nz))
    for j in range(nz):
        e = np.zeros(nz)
        e[j] = eps
        F[:, j] = (model.f(z0 + e, 0.0, dt) - model.f(z0 - e, 0.0, dt)) / (2 * eps)
    G = ((model.f(z0, eps, dt) - model.f(z0, -eps, dt)) / (2 * eps)).reshape(-1, 1)
    H = np.asarray(model.H(z0, 0.0), dtype=np.float64)
    D = ((model.h(z0, eps) - model.h(z0, -eps)) / (2 * eps)).reshape(-1, 1)
    return F, G, H, D, np.asarray(model.F(z0, 0.0, dt), dtype=np.float64)


def _steady_gain(estimator: Any, F_cov: FloatArray, H: FloatArray) -> FloatArray:
    """The Kalman gain the filter settles to at upright: the steady-state filter's own, or
    P⁻ H' (H P⁻ H' + R)⁻¹ with P⁻ the filtering Riccati equation's solution."""
    from upright.estimate.kalman import SteadyStateKalman

    if isinstance(estimator, SteadyStateKalman):
        return np.asarray(estimator.K, dtype=np.float64)
    Q = np.asarray(estimator.Q, dtype=np.float64)
    R = np.asarray(estimator.R, dtype=np.float64)
    try:
        P = solve_discrete_are(F_cov.T, H.T, Q, R)
    except (ValueError, np.linalg.LinAlgError):  # iterate the recursion instead
        P = np.eye(F_cov.shape[0])
        for _ in range(100000):
            S = H @ P @ H.T + R
            try:
                Pf = P - P @ H.T @ np.linalg.solve(S, H @ P)
            except np.linalg.LinAlgError:
                raise DesignError("the estimator's steady-state gain cannot be computed (its "
                                  "innovation covariance is singular): check the estimator's "
                                  "noise settings") from None
            nxt = F_cov @ Pf @ F_cov.T + Q
            if np.max(np.abs(nxt - P)) <= 1e-15 * max(1.0, float(np.max(np.abs(P)))):
                P = nxt
                break
            P = nxt
    S = H @ P @ H.T + R
    return np.asarray(np.linalg.solve(S, H @ P).T, dtype=np.float64)


def _tilt_filter(est: Any, y0: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """A hobby tilt filter's tick about upright at rest, as z⁺ = F_z z + F_y y on its floats
    [x, ẋ, θ, θ̇] and the tilt Kalman's gyro bias (central differences of the filter's own
    :func:`~upright.estimate.filters.tilt_update`, its covariance settled at rest first)."""
    from upright.estimate.filters import tilt_update

    fp = est.params()
    rest = [float(v) for v in y0] + [math.nan] * (4 - len(y0))
    settled = [0.0] * 9
    for _ in range(int(60.0 / dt)):  # a minute at rest: the tilt Kalman's P converges
        tilt_update(fp, settled, rest[0], rest[1], rest[2], rest[3], dt)
    from upright.estimate.filters import TILT_KALMAN

    ny = len(y0)
    nz = 5 if fp[0] == TILT_KALMAN else 4  # the others keep no bias: its float stays 0

    def tick(z: FloatArray, y: FloatArray) -> FloatArray:
        fs = list(settled)
        fs[:nz] = [float(v) for v in z]
        reading = [float(v) for v in y] + [math.nan] * (4 - ny)
        tilt_update(fp, fs, reading[0], reading[1], reading[2], reading[3], dt)
        return np.array(fs[:nz])

    z0, eps = np.array(settled[:nz]), 1e-6
    F_z = np.zeros((nz, nz))
    F_y = np.zeros((nz, ny))
    for j in range(nz):
        e = np.zeros(nz)
        e[j] = eps
        F_z[:, j] = (tick(z0 + e, y0) - tick(z0 - e, y0)) / (2 * eps)
    for j in range(ny):
        e = np.zeros(ny)
        e[j] = eps
        F_y[:, j] = (tick(z0, y0 + e) - tick(z0, y0 - e)) / (2 * eps)
    return F_z, F_y


_FILTERS: dict[tuple[Any, ...], tuple[Any, ...]] = {}
"""The estimators' linearisations, by what they depend on (not the LQR's weights: a search over
those rebuilds the loop, not its filter, whose tilt filters settle for a simulated minute)."""


def _linear_filter(config: DesignConfig, estimator: str, est: Any, y0: FloatArray, dt: float
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(F_z, F_y, F_b) of the estimator as z⁺ = F_z z + F_y y + F_b b: the model-based ones at
    their steady-state gain, the tilt filters by central differences of their tick."""
    # the parts it depends on, held in the entry so that their ids stay theirs
    parts = (config.robot, config.drive, config.tables)
    key = (estimator, dt, *(id(p) for p in parts))
    if key in _FILTERS:
        return _FILTERS[key][1]  # type: ignore[no-any-return]  # the cached triple
    if estimator in names(model_based=True):
        F_e, G_e, H_e, D_e, F_cov = _jacobians(est.model, dt)
        L_e = _steady_gain(est, F_cov, H_e)
        IKH = np.eye(F_e.shape[0]) - L_e @ H_e
        found = (IKH @ F_e, L_e, IKH @ G_e - L_e @ D_e)
    else:
        F_z, F_y = _tilt_filter(est, y0, dt)
        found = (F_z, F_y, np.zeros((F_z.shape[0], 1)))
    if len(_FILTERS) >= 64:
        _FILTERS.clear()
    _FILTERS[key] = (parts, found)
    return found


def _held(plant: Any, dt: float) -> tuple[FloatArray, Any]:
    """Φ of the plant's zero-order hold over dt, and what a latency τ makes of its input:
    (whole periods, Γ_late, Γ_early) — within a period the plant sees the previous command for
    the fraction of τ beyond whole periods (Γ_early), then the new one (Γ_late). ``plant``:
    a model with A and B (or the pair itself)."""
    A_c, B_c = ((np.asarray(plant[0], float), np.asarray(plant[1], float))
                if isinstance(plant, tuple) else
                (np.asarray(plant.A, float), np.asarray(plant.B, float)))

    def hold(t: float) -> tuple[FloatArray, FloatArray]:
        """(e^{At}, ∫₀ᵗ e^{As} ds B) of the plant: its zero-order hold over t."""
        return zero_order_hold(A_c, B_c, t)

    Phi, Gamma = hold(dt)

    def late(latency: float) -> tuple[int, FloatArray, FloatArray]:
        whole = math.floor(latency / dt + 1e-12)
        frac = latency / dt - whole
        if frac < 1e-12:
            frac = 0.0
        if frac > 0.0:
            E_b, G_b = hold((1.0 - frac) * dt)
            _, G_a0 = hold(frac * dt)
            return whole, G_b, E_b @ G_a0
        return whole, Gamma, np.zeros_like(Gamma)

    return Phi, late


DLPF_CHANNELS = ("accel_fwd", "accel_up", "gyro", "yaw")
"""The channels the MPU-6050's DLPF filters (the encoders' are not)."""


def _dlpf(plant: Any, C_y: FloatArray, D_y: FloatArray, channels: tuple[str, ...],
          bandwidth: float) -> tuple[tuple[FloatArray, FloatArray], FloatArray, FloatArray]:
    """The plant with the IMU's DLPF on its readings: each filtered channel through a
    2nd-order Butterworth low-pass at ``bandwidth`` Hz (ω_c² / (s² + √2 ω_c s + ω_c²), the
    analogue of the part's 1 kHz digital filter: a group delay of √2/ω_c at low
    frequencies, 2.4 ms at 94 Hz) driven by the continuous measurement C x + D u, so the
    hold discretises it exactly with the plant (a reading whose linearisation is zero, the
    upright robot's a_up, has nothing to filter). Returns the augmented (A, B) and the
    readings' C and D on the augmented state (filtered rows read the filter, and lose D: the
    filter has no feedthrough)."""
    A, B = np.asarray(plant.A, float), np.asarray(plant.B, float)
    n = A.shape[0]
    rows = [i for i, name in enumerate(channels) if name in DLPF_CHANNELS
            and (np.any(C_y[i] != 0.0) or np.any(D_y[i] != 0.0))]  # a row the loop reads
    w = 2 * math.pi * bandwidth
    Af = np.array([[0.0, 1.0], [-w * w, -math.sqrt(2.0) * w]])
    Bf = np.array([[0.0], [w * w]])
    nf = 2 * len(rows)
    A_aug = np.zeros((n + nf, n + nf))
    B_aug = np.zeros((n + nf, B.shape[1]))
    A_aug[:n, :n], B_aug[:n] = A, B
    C_aug = np.hstack([C_y, np.zeros((C_y.shape[0], nf))])
    D_aug = D_y.copy()
    for j, row in enumerate(rows):
        f = n + 2 * j
        A_aug[f:f + 2, f:f + 2] = Af
        A_aug[f:f + 2, :n] = Bf @ C_y[row:row + 1]
        B_aug[f:f + 2] = Bf @ D_y[row:row + 1]
        C_aug[row] = 0.0
        C_aug[row, f] = 1.0
        D_aug[row] = 0.0
    return (A_aug, B_aug), C_aug, D_aug


def _check_linearised(estimator: str | None) -> None:
    """Refuse an estimator whose loop the margins cannot build (the registry says which)."""
    if estimator is not None and estimator not in names(linearised=True):
        raise ConfigError(f"margins: estimator = {estimator!r}: expected one of "
                          f"{', '.join(names(linearised=True))} (the estimators whose loop "
                          "the margins can build)")


def sampled_loop(config: DesignConfig, estimator: str | None = None, *,
                 dlpf: bool = True, design: DesignConfig | None = None) -> Loop:
    """The loop at the config's rate and delay, through ``estimator`` (None: the controller
    reads the true state each tick), the IMU's readings through its DLPF (``dlpf``: the delay
    the part's filter adds, which the design does not know; :func:`_dlpf`).

    ``design`` (another config of the same robot: ``upright design --compare``) puts its
    LQR, its PWM mapper's motor numbers and its estimator on ``config``'s robot, motors,
    battery, rate and delay: the old design on the robot as identified."""
    from upright.estimate.kalman import LinearFilterModel

    assert config.scenario is not None
    design = config if design is None else design
    if (design.drive is None and config.drive is not None) or (
            design.drive is not None and config.drive is None):
        raise ConfigError("--compare: one config has [motor] and the other not: expected "
                          "the same robot, before and after identification")
    _check_linearised(estimator)
    rate = config.scenario.rate
    dt = 1.0 / rate
    K = _gain(design)
    robot = config.robot
    base = robot.linearize()  # on the torque (force): the plant without motors
    n = base.n_states
    suite = config.sensors(default=True) if estimator is not None else None
    plant, K_d, told_held, told_x, applied, emf = _duty_plant(config, design, K, base)
    if suite is not None:
        assert estimator is not None
        est = design.estimator(estimator, suite, rate)
        true = LinearFilterModel.from_robot(robot, suite, dt)
        # the plant's measurements: C x + D τ, τ the torque the held duty gives at the true x
        C_y = true.C[:, :n] + true.D @ emf
        D_y = true.D * applied
        # the estimator as z⁺ = F_z z + F_y y + F_b b (b: the input it is told)
        F_z, F_y, F_b = _linear_filter(design, estimator, est, true.y0, dt)
    delay = config.delay_ticks
    n_plant = n
    held_plant: Any = plant
    bandwidth = _filtered_at(suite) if dlpf else None
    if bandwidth is not None:
        assert suite is not None
        held_plant, C_y, D_y = _dlpf(plant, C_y, D_y, tuple(suite.channels), bandwidth)
        n = held_plant[0].shape[0]  # the plant and the filter's states
    Phi, late = _held(held_plant, dt)

    def build(latency: float) -> Loop:
        whole, G_late, G_early = late(latency)
        nh = whole + 1  # w_{k−1} … w_{k−whole−1}
        nz = 0 if suite is None else F_z.shape[0]
        nb = 0 if suite is None else 1
        sizes = [n, nh, nz, nb, delay]
        offsets = np.cumsum([0, *sizes])
        N = int(offsets[-1])

        def parts(s: FloatArray) -> list[FloatArray]:
            return [s[offsets[i]:offsets[i + 1]] for i in range(len(sizes))]

        def step(s: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
            """One tick, on many states at once: s (N, M) and w (M,) → (s⁺, held (M,))."""
            x, hist, z, b, queue = parts(s)
            if suite is None:
                x_hat = x
                z_next = z
            else:
                y = C_y @ x + D_y @ hist[whole:whole + 1]
                z_next = F_z @ z + F_y @ y + F_b @ b
                x_hat = z_next[:n_plant]
            command = -(K_d @ x_hat[:n_plant])  # (1, M)
            held = queue[delay - 1:delay] if delay >= 1 else command
            queue_next = np.vstack([command, queue[:-1]]) if delay >= 1 else queue
            b_next = told_held * held + told_x @ x_hat[:n_plant] if nb else b
            applied_now = w[None, :] if whole == 0 else hist[whole - 1:whole]  # held now
            x_next = Phi @ x + G_late @ applied_now + G_early @ hist[whole:whole + 1]
            hist_next = np.vstack([w[None, :], hist[:-1]])
            return np.vstack([x_next, hist_next, z_next, b_next, queue_next]), held[0]

        # the tick is linear: its matrices are its images of the unit states and input
        A, C = step(np.eye(N), np.zeros(N))
        B = step(np.zeros((N, 1)), np.ones(1))[0]
        C = C.reshape(1, -1)
        name = f"LQR at {rate:g} Hz" if suite is None else f"LQR + {estimator} at {rate:g} Hz"
        if bandwidth is not None:
            name += f", the IMU through its {bandwidth:g} Hz DLPF"
        return Loop(A, B, C, dt, name, latency=build)

    return build(0.0)


def _filtered_at(suite: Any) -> float | None:
    """The bandwidth (Hz) of the DLPF the suite's IMU readings pass through, where the loop
    reads one of its channels; None where it reads none, or the part has no filter."""
    imu = suite.imu if isinstance(suite, SensorSuite) else None
    if imu is None or not math.isfinite(imu.bandwidth):
        return None
    return float(imu.bandwidth) if any(c in DLPF_CHANNELS for c in suite.channels) else None


def _duty_plant(config: DesignConfig, design: DesignConfig, K: FloatArray, base: Any
                ) -> tuple[Any, FloatArray, float, FloatArray, float, FloatArray]:
    """With motors, the plant with the duty in at the battery the motors have; the LQR's
    gain on the duty at the battery ``design``'s mapper believes; what the estimator is told
    a held duty and the state give; the torque a held duty gives the plant; the back-EMF's
    torque per state. Without, the plant on the force, and ones and zeros."""
    n = base.n_states
    if config.drive is None:
        return base, K, 1.0, np.zeros((1, n)), 1.0, np.zeros((1, n))
    from upright.actuate.pwm import damping, duty_model, torque_per_volt

    d, mapper = config.drive, design.drive
    assert mapper is not None
    V = d.battery.open_circuit  # what the battery gives the motors
    believed = mapper.battery_voltage()  # what the mapper scales by
    plant = duty_model(config.robot, d.motor, V, d.motors)
    beta = torque_per_volt(mapper.motor, mapper.motors)  # what the mapper believes
    C_w = np.array([[0.0, 1.0 / d.wheel_radius, 0.0, 1.0]])
    K_d = K / (beta * believed)  # duty = −K_d x̂: the mapper scales, no feed-forward
    emf = -damping(d.motor, d.motors) * C_w  # τ = β V d + emf·x: what a duty gives
    # the estimator is told the command at standstill (believed_command): its model has the
    # damping
    applied = torque_per_volt(d.motor, d.motors) * V  # what a held duty gives the plant
    return plant, K_d, beta * believed, np.zeros((1, n)), applied, emf


def loop_margins(config: DesignConfig, estimators: tuple[str, ...] | None = None
                 ) -> list[dict[str, Any]]:
    """The margins of the continuous LQR, the sampled state feedback and the sampled loop
    through each of ``estimators`` (default: the config's own), as rows for the design report;
    the turning robot's (:func:`turning_loop`) broken at both wheels' duties at once and at
    each wheel's alone, with the true state and through the estimator."""
    from upright.config.tables import ConfigFile
    from upright.robust.margins import margins
    from upright.robust.turning import TURNING_LOOPS, turning_loop

    tables = config.tables or ConfigFile()
    if estimators is None:  # the config's own, where the margins can build its loop
        kind = tables.estimator.kind
        estimators = (kind,) if kind in names(linearised=True) else ()
    if config.turning:  # broken at both wheels at once, and at each alone
        sensed = [None, *estimators] if tables.sensors is not None else [None]
        loops = [(f"{kind or 'sampled'}:{broken}", turning_loop(config, kind, broken))
                 for kind in sensed for broken in TURNING_LOOPS]
    else:
        loops = [("lqr", ideal_loop(config)), ("sampled", sampled_loop(config))]
        loops += [(kind, sampled_loop(config, kind)) for kind in estimators]
    rows = []
    for key, loop in loops:
        row = {"loop": key, "name": loop.name, **margins(loop).as_dict()}
        growth = loop.growth()  # max|z| − 1, or max Re s
        rate = growth if loop.dt is None else math.log1p(growth) / loop.dt
        row["growth_per_s"] = None if row["stable"] else rate  # its e-fold rate, unstable
        rows.append(row)
    return rows
