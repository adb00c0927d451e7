r"""Balancing: a closed-loop log of the robot driving slowly while a small pseudo-random
excitation is added to its command (:class:`~upright.control.excitation.Excited`), and a
grey-box fit of the whole model — the centre of mass's height l, the body's inertia I and the
motors' torque scale — with the config's values (what the earlier experiments found) as
priors.

The robot is unstable without its controller, so its model cannot be run open-loop against the
log: the fit is the **prediction error** method (Ljung; MATLAB's ``greyest``). For each
candidate θ the linear model about upright (the plant's own linearisation with θ's values, the
motors' back-EMF in it, as :func:`~upright.actuate.pwm.duty_model`), sampled at the loop rate
(zero-order hold), drives a steady-state Kalman filter through the log: the logged duty (none
inside the deadband) times the battery gives the torque, less the motors' Coulomb friction.
The filter predicts each sample from the ones before, and the fit minimises its whitened
innovations

    e_k = y_k − C x̂_k⁻ − D τ_{k−1},    y = [gyro, accel_fwd, encoder]

(the accelerometer feels the accelerations the torque just gave, hence D) with the gyro's
bias and scale error and the accelerometer's bias, and the priors as extra residuals. The 95%
intervals come from the fit's covariance, robust to innovations correlated over a second
(Newey–West).

Chosen here: the robot **drives** (0.15 m/s) during the experiment. The gearmotors' Coulomb
friction is a large torque (on the hobby robot a fifth of m g l) whose sign is the wheels'
speed relative to the body; balancing in place, that speed hovers about zero, below what the
encoder resolves in a tick, and the friction's sign cannot be told from the log — the fit then
misses l by 13% and I by 45%. Driving, the wheels turn one way and the friction is a known
constant. The fit warns when the wheels reversed in more than a few ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are
from scipy.optimize import least_squares

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._checks import FloatArray
from upright.actuate.motors import DCMotor
from upright.errors import ParameterError
from upright.identify.fit import Estimate, covariance, jackknife
from upright.plants.wheeled import WheeledRobot

__all__ = ["EXPERIMENT", "BalanceFit", "balance_log", "channel_sigmas", "fit_balance"]

EXPERIMENT = {"seconds": 15.0, "speed": 0.15, "amplitude": 0.01, "switch": 0.1}
"""The balancing experiment: 15 s driving at 0.15 m/s, ±0.01 duty switching sign with
probability 0.1 a tick."""

PROCESS = (0.01, 0.2)
"""The filter's process noise at unit scale: white accelerations (m/s², rad/s² per √Hz) on ẍ and
θ̈ — what the linear model leaves out. Its scale is fitted with the rest, by maximum likelihood
(a log's own level of it): in closed loop the prediction-error fit is consistent only with the
right noise model, and a fixed level five times too high biased l by −3.3% on the smooth drive
(−2 to −5% over 12 seeds) and by up to 24% on a swaying one."""
BURN_IN = 1.0  # s of innovations left out while the filter settles from its guess
LAG_SECONDS = 1.0  # the innovations' correlation the intervals allow for
ACCEL_SCALE_SIGMA = 0.01  # the accelerometer's scale: the MPU-6050's ±3% as 3σ
JACKKNIFE = 1.0  # s: the pieces of the log the jackknife leaves out in turn
SCALE_SIGMA = 0.03
"""The gyro scale factor's prior: the MPU-6050's ±3% tolerance as one σ. The log pins the scale
(the accelerometer's gravity and the encoder see the same tilt) once the noise model is right;
a tighter prior pulled a 3% error towards 0 and l with it, outside its interval."""
SMOOTH = 0.05  # rad/s: the friction's sign, smoothed over the measured speed's resolution
SPAN = 2  # ticks each side of the centred difference that measures the wheels' speed
TRUST = 1.0  # rad/s: the wheels this near reversing, their friction is not known (below)
HOLD = 0.05  # s after it that the filter still carries the torque error
REVERSALS = 0.02  # the fraction of ticks with the wheels reversing beyond which it warns


@dataclass(frozen=True)
class BalanceFit:
    """The estimates, the whitened innovations' RMS (1 when the noise is as modelled), the
    log's ticks and its warnings; ``measured`` and ``predicted`` the three channels (gyro,
    accel_fwd, encoder; biases and scale taken off) and the filter's one-tick predictions of
    them, for the plot."""

    estimates: tuple[Estimate, ...]
    whitened_rms: float
    samples: int
    warnings: tuple[str, ...]
    measured: FloatArray
    predicted: FloatArray

    def __getitem__(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)


def fit_balance(duty: FloatArray, battery: FloatArray, gyro: FloatArray, accel_fwd: FloatArray,
                encoder: FloatArray, *, rate: float, robot: WheeledRobot, motor: DCMotor,
                imu_height: float, sigma: tuple[float, float, float],
                prior: float = 0.5, bandwidth: float | None = None) -> BalanceFit:
    """Fit the balancing log (one row a tick: the duty applied, the battery read, and the
    gyro, forward accelerometer and encoder read at the tick's start). ``robot`` and ``motor``
    are the config's: the start and the priors (l, I and the torque scale each ± ``prior``
    relative); ``sigma`` the three channels' noise per sample (rad/s, m/s², rad);
    ``bandwidth`` the IMU's DLPF (Hz): its noise is then coloured, the filter's noise states
    beside the robot's in the model (:func:`_coloured`). Without it the noise is read as
    white, which behind a narrow filter is wrong: on the hobby robot behind 21 Hz with its gyro
    3% off, the white model's intervals missed I and the scale on 10 of 12 logs, the coloured
    one's on none (``tests/test_identify_balance.py``)."""
    columns = [np.asarray(a, dtype=np.float64) for a in (duty, battery, gyro, accel_fwd,
                                                         encoder)]
    n = columns[0].size
    for name, values in zip(("duty", "battery", "gyro", "accel_fwd", "encoder"), columns,
                            strict=True):
        if values.size != n or not np.all(np.isfinite(values)):
            raise ParameterError(f"balance.{name}", "missing or non-finite samples",
                                 "a finite value every tick")
    duty, battery, gyro, accel, enc = columns
    if n < 10 * rate:
        raise ParameterError("balance", f"{n} ticks", f"at least 10 s of balancing "
                             f"({10 * rate:g} ticks at this rate)")
    dt = 1.0 / rate
    volts = np.where(np.abs(duty) < motor.deadband, 0.0, duty) * battery
    w, sign, warnings = _wheels(enc, duty, dt)
    y = np.column_stack([gyro, accel, enc])
    start = np.array([robot.com_height, robot.I, 1.0])
    burn = round(BURN_IN * rate)
    friction = robot.motors * motor.friction_torque

    def innovations(q: FloatArray, accel_scale: float = 0.0
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        Phi, Gamma, C, D, L, W, beta = _model(q[:3], robot, motor, imu_height, sigma, dt,
                                              noise_model,
                                              float(np.exp(q[6])))
        measured = ((y - np.array([q[3], q[4], 0.0]))
                    / np.array([1.0 + q[5], 1.0 + accel_scale, 1.0]))
        e = _innovations(Phi, Gamma, C, D, L, measured, volts * beta - friction * sign,
                         robot.wheel_radius)
        return measured, e, W

    keep = _trusted(w, burn, round(HOLD * rate))

    noise_model = None if bandwidth is None else _coloured(sigma, bandwidth, dt)
    # log det R: log det S never below it
    floor = float(np.sum(np.log(np.square(sigma if noise_model is None else noise_model[3]))))

    def residual(q: FloatArray, accel_scale: float = 0.0) -> FloatArray:
        _, e, W = innovations(q, accel_scale)
        white = (e[keep] @ W.T).reshape(-1)
        # the likelihood's log det S (W = S^-½): Σ e'S⁻¹e + n log det S is the Gaussian
        # negative log-likelihood, so the process noise's scale is fitted by it
        logdet = -2.0 * float(np.sum(np.log(np.diag(W))))
        return np.concatenate([white, [math.sqrt(max(keep.size * (logdet - floor), 0.0))],
                               (q[:3] - start) / (prior * start), [q[5] / SCALE_SIGMA]])

    x0 = np.array([*start, float(np.mean(gyro)), 0.0, 0.0, 0.0])
    result = least_squares(residual, x0,
                           x_scale=np.array([*start * 0.1, 0.01, 0.01, 0.01, 1.0]),
                           bounds=([1e-3, 1e-6, 0.1, -1.0, -5.0, -0.2, -7.0],
                                   [2.0, 1.0, 10.0, 1.0, 5.0, 0.2, 7.0]))
    p = result.x
    white = result.fun[:-5]
    sd = _intervals(result, residual, keep, white.size, rate)
    estimates = (
        Estimate.normal("com_height", p[0], sd[0], "m", positive=True,
                        config="wheeled_robot.com_height"),
        Estimate.normal("body_inertia", p[1], sd[1], "kg·m²", positive=True,
                        config="wheeled_robot.body_inertia"),
        Estimate.normal("torque_scale", p[2], sd[2], "", positive=True),
        Estimate.normal("gyro_bias", p[3], sd[3], "rad/s"),
        Estimate.normal("accel_bias", p[4], sd[4], "m/s^2"),
        Estimate.normal("gyro_scale_error", p[5], sd[5], ""),
    )
    for e in estimates[:3]:
        if e.ci is not None and e.value is not None and e.ci[1] - e.ci[0] > prior * e.value:
            warnings.append(f"{e.name}: the log barely narrows its prior (excite more, or "
                            "log longer)")
    measured, errors, _ = innovations(p)
    return BalanceFit(estimates=estimates, whitened_rms=float(np.sqrt(np.mean(white**2))),
                      samples=n, warnings=tuple(warnings), measured=measured,
                      predicted=measured - errors)


def _wheels(enc: FloatArray, duty: FloatArray, dt: float
            ) -> tuple[FloatArray, FloatArray, list[str]]:
    """The wheels' speed relative to the body over each tick, from the encoder (it reads that
    very rotation) by a centred difference; the sign the friction takes (smoothed); and what
    the log does that the fit cannot see well (standing wheels, a saturated duty)."""
    n, m = enc.size, SPAN
    padded = np.concatenate([np.full(m, enc[0]), enc, np.full(m + 1, enc[-1])])
    w = (padded[2 * m + 1:2 * m + 1 + n] - padded[:n]) / ((2 * m + 1) * dt)
    warnings: list[str] = []
    reversing = float(np.mean(np.abs(w) < 2 * SMOOTH))
    if reversing > REVERSALS:
        warnings.append(f"the wheels stood or reversed in {100 * reversing:.0f}% of the ticks: "
                        "the friction's sign is uncertain there (drive faster during the "
                        "experiment)")
    if np.max(np.abs(duty)) >= 1.0:
        warnings.append("the duty reached full scale: the linear model does not see the "
                        "saturation (a smaller excitation, or a gentler design)")
    return w, np.tanh(w / SMOOTH), warnings


def _intervals(result: Any, residual: Any, keep: Any, n_white: int, rate: float
               ) -> FloatArray:
    """Each parameter's σ from the fit ``result`` (its ``n_white`` whitened innovations first,
    then the noise's row and the priors'): the covariance at the fitted noise level, never
    narrower than the jackknife's over the log's seconds (the ticks ``keep``), and the
    accelerometer's scale error considered."""
    # the intervals at the fitted noise level (a nuisance: its row and column left out), the
    # priors as priors
    rows = np.r_[np.arange(n_white), np.arange(n_white + 1, result.fun.size)]
    cov = covariance(result.jac[rows][:, :6], result.fun[rows],
                     lags=3 * round(LAG_SECONDS * rate), priors=4)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # what the model leaves out (the accelerometer's scale, the gearbox's stiction, the DLPF)
    # varies along the log: the intervals are never narrower than a jackknife's over its
    # seconds (each left out in turn, one Gauss-Newton step from the whole fit)
    J, f = result.jac[rows][:, :6], result.fun[rows]
    tick = np.concatenate([np.repeat(keep, 3), np.full(rows.size - n_white, -1)])
    chunk = np.where(tick >= 0, tick // round(JACKKNIFE * rate), -1)
    spread = jackknife(J, f, chunk) if np.unique(chunk[chunk >= 0]).size >= 5 else None
    if spread is not None:
        sd = np.maximum(sd, spread)
    # the accelerometer's scale error is the gravity reference's: the log cannot tell it from
    # the gyro's (the tilt both see), and fitted it took up what else the model misses. It is
    # considered instead (Schmidt): each estimate's shift per unit of it, by one Gauss-Newton
    # step, times the part's uncertainty, added to the variances
    eps = 1e-4
    moved = (residual(result.x, eps)[rows] - result.fun[rows]) / eps
    shift = -np.linalg.lstsq(J, moved, rcond=None)[0]
    return np.asarray(np.sqrt(sd**2 + (ACCEL_SCALE_SIGMA * shift) ** 2))


def channel_sigmas(suite: Any) -> tuple[float, float, float]:
    """The three channels' noise per sample that :func:`fit_balance` takes (gyro, accel_fwd,
    encoder: the IMU's behind its DLPF, and one count's rounding), from a sensor suite with an
    IMU and an encoder on the motors."""
    imu, encoder = suite.imu, suite.encoder
    return (imu.gyro.sigma(imu.bandwidth), imu.accel.sigma(imu.bandwidth),
            encoder.radians_per_count / math.sqrt(12.0))


def balance_log(config: Any, *, robot: Any = None, seed: int = 0,
                **experiment: float) -> dict[str, FloatArray]:
    """The simulated balancing experiment's log (the documented CSV's columns): ``config``'s
    controller and estimator, with the excitation, driving ``robot`` (default the config's own;
    a test's hidden truth otherwise) at the experiment's speed, from rest."""
    from upright.sim.simulate import Scenario

    settings = {**EXPERIMENT, **experiment}
    scenario = config.scenario
    suite = config.sensors(default=True)
    speed = settings["speed"]
    run = Scenario(x0=np.zeros(4), duration=settings["seconds"], rate=scenario.rate,
                   substeps=scenario.substeps).simulate(
        config.robot if robot is None else robot,
        config.controller("lqr", excitation={"amplitude": settings["amplitude"],
                                             "switch": settings["switch"], "seed": seed}),
        actuator=config.actuator, sensors=suite,
        estimator=config.estimator((config.tables.estimator.kind if config.tables else "ekf"),
                                   suite, scenario.rate),
        seed=seed, tilt_limit=config.tilt_limit, label="balancing experiment",
        reference=lambda t: [speed * t, speed, 0.0, 0.0])
    columns = {"t": np.asarray(run.tk)}
    columns.update({name: run.y[:, i] for i, name in enumerate(run.meta["channels"])})
    columns["duty"] = run.u_held[:, 0]
    columns["battery"] = terminal_column(config.actuator, run)
    if run.status != "completed":
        raise ParameterError("balance", run.reason, "a run that stays up: a smaller "
                             "excitation, or a slower drive")
    return columns


def terminal_column(drive: Any, run: Any) -> FloatArray:
    """The battery column of a simulated log: what the monitor reads at the terminals over each
    period, the sag of the duty's current at the wheels' mean speed in it (issue 26: it was
    the open-circuit voltage, where the docs and a real robot's divider give the terminal
    voltage)."""
    N, S = run.tk.size, int(run.meta["substeps"])
    x = np.asarray(run.x)[: N * S]
    r = float(drive.wheel_radius)
    speeds = (x[:, 1] / r + x[:, 3]).reshape(N, S).mean(axis=1)
    duty = np.asarray(run.u_held)[:, 0]
    return np.array([drive.terminal_voltage(d, w) for d, w in zip(duty, speeds, strict=True)])


def _trusted(w: FloatArray, burn: int, hold: int) -> NDArray[np.intp]:
    """The ticks whose innovations the fit weighs: after the burn-in, and not within ``hold``
    ticks after the wheels' speed came within :data:`TRUST` of zero (the Coulomb friction's
    sign, and whether the gearbox stuck, is not known there: a torque error of the friction's
    size the filter carries on for a few ticks)."""
    near = np.abs(w) < TRUST
    if hold > 0 and near.any():
        spread = np.convolve(near.astype(np.float64), np.ones(hold + 1))[: w.size] > 0
    else:
        spread = near
    keep = ~spread
    keep[:burn] = False
    return np.flatnonzero(keep)


def _coloured(sigma: tuple[float, float, float], bandwidth: float, dt: float
              ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The gyro's and the accelerometer's noise behind the part's DLPF (``bandwidth`` Hz) read
    every ``dt``, in innovations form (:func:`upright.sense.dlpf.innovations`): n = ρ (c ξ + e),
    ξ' = Φ_s ξ + k e, e ~ N(0, σ_e²), each axis's density ρ from its per-sample σ. Returns Φ_s,
    k, c (of a unit density) and the three channels' innovations' σ (the encoder's white)."""
    from upright.sense.dlpf import autocovariance, innovations

    Phi_s, k, c, sigma_e = innovations(bandwidth, dt)
    per_sample = math.sqrt(float(autocovariance(bandwidth, dt, 1)[0]))  # ρ = 1's σ a read
    scale = np.array([sigma[0] / per_sample, sigma[1] / per_sample])  # the axes' ρ
    return (np.asarray(Phi_s, float), np.asarray(k, float), np.asarray(c, float),
            np.array([scale[0] * sigma_e, scale[1] * sigma_e, sigma[2]]))


def _model(p: FloatArray, robot: WheeledRobot, motor: DCMotor, imu_height: float,
           sigma: tuple[float, float, float], dt: float, coloured: Any = None,
           noise: float = 1.0) -> tuple[Any, ...]:
    """Φ, Γ, C, D, the steady-state gain L, the innovations' whitening W and the torque per
    volt β of θ = (l, I, torque scale)."""
    from upright.actuate.pwm import duty_model
    from upright.control.design import discretize

    plant = replace(robot, com_height=p[0], body_inertia=p[1])
    scaled = replace(motor, resistance=motor.resistance / p[2])  # the torque scale, as 1/R
    beta = plant.motors * scaled.efficiency * scaled.torque_constant / scaled.resistance
    B = plant.linearize().B  # torque in: the back-EMF is in A (duty_model's)
    model = duty_model(plant, scaled, 1.0, plant.motors).replace(B=B, input_names=("tau",))
    A = model.A
    sampled = discretize(model, dt)
    Phi, Gamma = sampled.A, sampled.B[:, 0]
    g, h = plant.gravity, imu_height
    C = np.array([[0.0, 0.0, 0.0, 1.0],
                  A[1] - h * A[3] + g * np.array([0.0, 0.0, 1.0, 0.0]),
                  [1.0 / plant.wheel_radius, 0.0, 1.0, 0.0]])
    D = np.array([0.0, B[1, 0] - h * B[3, 0], 0.0])
    Q = noise * np.diag([0.0, PROCESS[0] ** 2, 0.0, PROCESS[1] ** 2]) * dt + 1e-14 * np.eye(4)
    cross = None
    if coloured is not None:  # the IMU's noise states beside the robot's
        Phi, Gamma, C, Q, R, cross = _with_noise_states(Phi, Gamma, C, Q, coloured)
    else:
        R = np.diag(np.square(sigma))
    P = solve_discrete_are(Phi.T, C.T, Q, R, s=cross)
    S = C @ P @ C.T + R
    if cross is None:
        L = P @ C.T @ np.linalg.inv(S)
    else:  # the predictor's gain (Φ P C' + S_wv) S⁻¹, as the kernel applies it: Φ (x + L e)
        L = np.linalg.solve(Phi, (Phi @ P @ C.T + cross) @ np.linalg.inv(S))
    W = np.linalg.inv(np.linalg.cholesky(S))
    return Phi, Gamma, C, D, L, W, beta


def _with_noise_states(Phi: FloatArray, Gamma: FloatArray, C: FloatArray, Q: FloatArray,
                       coloured: Any) -> tuple[FloatArray, ...]:
    """The robot's model with the gyro's and the accelerometer's DLPF noise as states
    (:func:`_coloured`): Φ, Γ, C, the process noise, the innovations' R and their
    cross-covariance S_wv (the same e drives a noise state and its reading)."""
    Phi_s, k, c, sig = coloured
    m = Phi_s.shape[0]
    n = Phi.shape[0] + 2 * m
    Phi_a = np.zeros((n, n))
    Phi_a[:4, :4] = Phi
    Phi_a[4:4 + m, 4:4 + m] = Phi_s
    Phi_a[4 + m:, 4 + m:] = Phi_s
    C_a = np.zeros((3, n))
    C_a[:, :4] = C
    Q_a = np.zeros((n, n))
    Q_a[:4, :4] = Q
    cross = np.zeros((n, 3))
    for axis in range(2):  # n = ρ c ξ + ρ e with ρ e the innovation: ξ scaled by ρ
        block = slice(4 + axis * m, 4 + (axis + 1) * m)
        C_a[axis, block] = c
        Q_a[block, block] = np.outer(k, k) * sig[axis] ** 2
        cross[block, axis] = k * sig[axis] ** 2
    Q_a += 1e-14 * np.eye(n)
    return (Phi_a, np.concatenate([Gamma, np.zeros(2 * m)]), C_a, Q_a,
            np.diag(np.square(sig)), cross)


@njit(cache=True)
def _innovations(Phi: FloatArray, Gamma: FloatArray, C: FloatArray, D: FloatArray,
                 L: FloatArray, y: FloatArray, torque: FloatArray, r: float) -> FloatArray:
    """The steady-state filter's innovations over the log, driven by each tick's torque; it
    starts at rest, upright, where the encoder's first reading (wheels of radius r) says."""
    n, nx = y.shape[0], Phi.shape[0]
    e = np.zeros((n, 3))
    x = np.zeros(nx)
    x[0] = r * y[0, 2]
    tau_prev = 0.0
    for k in range(n):
        for i in range(3):
            pred = D[i] * tau_prev
            for j in range(nx):
                pred += C[i, j] * x[j]
            e[k, i] = y[k, i] - pred
        post = x.copy()
        for j in range(nx):
            for i in range(3):
                post[j] += L[j, i] * e[k, i]
        tau = torque[k]
        nxt = np.zeros(nx)
        for i in range(nx):
            acc = Gamma[i] * tau
            for j in range(nx):
                acc += Phi[i, j] * post[j]
            nxt[i] = acc
        x = nxt
        tau_prev = tau
    return e
