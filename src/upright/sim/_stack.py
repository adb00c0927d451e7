"""The compiled engine's full stack: one robot, IMU + encoder → estimator → controller (and
its wrappers) → limit → RK4, each robot's blocks compiled into their own copy of
:func:`stack_run` (:func:`_stack_kernel`), with the control tick of
:mod:`upright.sim._compiled`. Held to the reference tick bit for bit by the engines' tests."""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._cache import cached
from upright._codes import (
    CARTPOLE,
    NONFINITE,
    OK,
    PASS,
    ROBOT_MODEL,
)
from upright._specialise import specialised
from upright.errors import ParameterError
from upright.estimate import filters
from upright.estimate._ekf import ekf_step
from upright.estimate._ekf_kinds import kernels
from upright.estimate._kf import kf_step, steady_step
from upright.estimate.kalman import ExtendedKalmanFilter, KalmanFilter, SteadyStateKalman
from upright.plants.integrate import DRIVE_NAMES, KIND_NAMES, PHYSICS, accel_now
from upright.sense._kernels import sample_imu_encoder
from upright.sim._compiled import (
    EST_EKF,
    EST_KF,
    EST_STEADY,
    EST_TILT,
    _tick_kernels,
    _tilt,
    believed_input,
    control_tick,
    controller_arrays,
    keep_wrapper_state,
    made,
    wrapper_arrays,
)

__all__ = ["run_fused_stack", "stack_cached", "stack_run"]


# Each compiled copy of the full-stack kernel has its own plant kind, drive law, estimator and
# physics (_stack_kernel); these are the names the template uses.
PK, DK, EK = CARTPOLE, PASS, EST_EKF
physics: Any = None


@numba.njit(cache=True, inline="always")
def _stopped(status: Any, event: Any, code: int, at: int) -> int:
    """The run stopped with ``code`` at ``at`` (a substep, or −1 − the tick); 1."""
    status[0] = code
    event[0] = at
    return 1


@numba.njit(cache=True, inline="always")
def _keep_sensed(k: int, y: Any, X: Any, gyro_bias: float, y_rec: Any, xtrue_rec: Any,
                 bias_rec: Any) -> None:
    """Tick k's measurements, true state and gyro bias, kept."""
    for n in range(y.shape[0]):
        y_rec[k, n] = y[n]
    for n in range(4):
        xtrue_rec[k, n] = X[n]
    bias_rec[k] = gyro_bias


@numba.njit(cache=True, inline="always")
def _keep_ekf(k: int, nis: float, z: Any, Pz: Any, innovation: Any, nis_rec: Any, z_rec: Any,
              P_rec: Any, innov_rec: Any) -> None:
    """Tick k's EKF diagnostics kept: its NIS, state, covariance and innovation."""
    nis_rec[k] = nis
    for n in range(z.shape[0]):
        z_rec[k, n] = z[n]
        for c in range(z.shape[0]):
            P_rec[k, n, c] = Pz[n, c]
    for n in range(innovation.shape[0]):
        innov_rec[k, n] = innovation[n]


@numba.njit(cache=True, inline="always")
def _keep_tick(k: int, S: int, x_hat: Any, u: float, F: float, xhat_rec: Any, ucmd_rec: Any,
               uheld_rec: Any, u_rec: Any) -> None:
    """Tick k's estimate, command and held input in the tick record (record="none" keeps
    none: (1, 0, 4)), and the held input on its substeps in the substep record."""
    if xhat_rec.shape[1] > 0:
        for n in range(4):
            xhat_rec[0, k, n] = x_hat[n]
        ucmd_rec[0, k, 0] = u
        uheld_rec[0, k, 0] = F
    if u_rec.shape[1] > 1:
        for j in range(k * S, (k + 1) * S):
            u_rec[0, j, 0] = F


def stack_run(q: Any, P: Any, X: Any, ctl: Any, est: Any, lo: float,
              hi: float, N: int, S: int, dt: float, floor: float, delay: int, dist: Any,
              rec: Any, u_rec: Any, xhat_rec: Any, ucmd_rec: Any, uheld_rec: Any, imu: Any,
              imu_state: Any, normals: Any, encoder: Any, y_rec: Any, xtrue_rec: Any,
              bias_rec: Any, prm: Any, z: Any, Pz: Any, Q: Any, Rd: Any, gate: Any,
              rejections: Any, repeats: Any, previous: Any, stuck_mask: Any, innovation: Any,
              counts: Any, nis_rec: Any, z_rec: Any, P_rec: Any, innov_rec: Any, status: Any,
              event: Any, flags: Any, ref: Any) -> int:
    """A full-stack run of one robot, for the plant kind PK and the drive law DK of its
    compiled copy (:func:`_stack_kernel`), whose physics is ``physics``. Returns the number
    of ticks run; status/event as in the physics kernels; flags[0] = 1 when the estimator's
    output was non-finite; ref the reference r_k per tick, (0, 4) for none."""
    ck, cp, cs, cs0, wk, wp, ws, ev, nev = ctl
    _, lin, fp, fs = est  # its kind: EK, the copy's constant
    height, g, root_dt = imu[0], imu[1], imu[2]
    scale, bias, walk = imu_state[0], imu_state[1], imu_state[2]
    dlpf, full_scale, lsb = imu_state[3:12], imu_state[12], imu_state[13]
    noise = imu_state[14:16]
    threshold, push_var = gate[0], gate[1]
    max_rejections, stuck_samples = int(gate[2]), int(gate[3])
    h = dt / S
    queue = np.zeros(delay + 1)
    F = believed = 0.0
    x_hat = np.zeros(4)
    y = np.empty(y_rec.shape[1])
    no_r = np.zeros(0)
    robot = np.int64(0)  # robot 0, typed as every kernel passes it (a literal 0 compiles anew)
    for k in range(N):
        # sense: the state and its derivative under the force of the last period
        xdd, thdd = accel_now(PK, DK, P, q, F, X, dist, 0, k * dt)
        sample_imu_encoder(X, xdd, thdd, g, height, scale, bias, walk, dlpf, full_scale, lsb,
                           normals[k], root_dt, encoder, y, noise)
        _keep_sensed(k, y, X, bias[2], y_rec, xtrue_rec, bias_rec)
        # estimate
        if k == 0:
            for n in range(4):
                x_hat[n] = X[n]
            nis = math.nan
        elif EK == EST_EKF:
            nis = ekf_step(prm, z, Pz, y, believed, dt, Q, Rd, threshold, max_rejections,
                           push_var, rejections, repeats, previous, stuck_mask,
                           stuck_samples, innovation, counts)
            for n in range(4):
                x_hat[n] = z[n]
        elif EK == EST_TILT:
            _tilt(fp, fs, y[0], y[1], y[2], y[3] if y.shape[0] > 3 else math.nan, dt)
            for n in range(4):
                x_hat[n] = fs[n]
        else:  # the linear Kalman filters: prm is the linear model's (Ad, Bd, C, D, y0)
            if EK == EST_KF:
                kf_step(z, Pz, y, believed, prm[5], lin[0], prm[7], lin[1], prm[9], Q, lin[2],
                        threshold, max_rejections, rejections)
            else:
                steady_step(z, y, believed, prm[5], lin[0], prm[7], lin[1], prm[9], lin[2])
            for n in range(4):
                x_hat[n] = z[n]
        if EK == EST_EKF:  # the EKF's diagnostics (the others keep none)
            _keep_ekf(k, nis, z, Pz, innovation, nis_rec, z_rec, P_rec, innov_rec)
        if not (math.isfinite(x_hat[0]) and math.isfinite(x_hat[1])
                and math.isfinite(x_hat[2]) and math.isfinite(x_hat[3])):
            flags[0] = _stopped(status, event, NONFINITE, -1 - k)
            return k
        # control, hold, limit
        r = ref[k] if ref.shape[0] > 0 else no_r
        u = control_tick(wk, wp, ws, cs0, ev, nev, ck, cp, cs, x_hat, r, dt, lo, hi)
        if not math.isfinite(u):
            _stopped(status, event, NONFINITE, -1 - k)
            return k
        queue[k % (delay + 1)] = u
        held = queue[(k + 1) % (delay + 1)] if k >= delay else 0.0
        F = min(max(held, lo), hi)
        believed = believed_input(wk, wp, ws, held, lo, hi)
        _keep_tick(k, S, x_hat, u, F, xhat_rec, ucmd_rec, uheld_rec, u_rec)
        # the plant
        code, gstop = physics(P, X, F, k * S, (k + 1) * S, h, floor, robot, dist, rec, q)
        if code != OK:
            _stopped(status, event, code, gstop)
            return k + 1
    return N



def _estimator_arrays(ekf: Any, ny: int) -> tuple[Any, ...]:
    """(est, prm, z, P, Q, Rd, gate, bookkeeping…) of the estimator for :func:`stack_run`: the
    EKF's own arrays, or the linear filters' and the tilt filters' with placeholders where the
    EKF has arrays they do not use (one compiled signature for every estimator)."""
    none = np.zeros(1)
    if isinstance(ekf, ExtendedKalmanFilter):
        a = ekf.kernel_arrays()
        return ((EST_EKF, (none, none, np.zeros((1, 1))), none, np.zeros(filters.TILT_STATE)),
                a.prm, a.z, a.P, a.Q, a.Rd, ekf.gate(), a.rejections, a.repeats, a.previous,
                a.stuck_mask, a.innovation, a.counts)
    ints = np.zeros(ny, dtype=np.int64)
    book = (np.zeros(4), ints, ints.copy(), np.zeros(ny), np.zeros(ny, dtype=np.bool_),
            np.zeros(ny), np.zeros((4, ny), dtype=np.int64))
    if isinstance(ekf, KalmanFilter | SteadyStateKalman):
        m = ekf.model
        gain = ekf.R if isinstance(ekf, KalmanFilter) else ekf.K
        kind = EST_KF if isinstance(ekf, KalmanFilter) else EST_STEADY
        P = ekf.P if isinstance(ekf, KalmanFilter) else np.zeros((6, 6))
        lin = (m.Bd[:, 0].copy(), m.D[:, 0].copy(), np.ascontiguousarray(gain))
        if isinstance(ekf, KalmanFilter):  # its gate: threshold and rejections, as the EKF's
            gate = np.array([ekf.threshold, 0.0, ekf.max_rejections, 0.0])
            book = (gate, ekf.rejections, *book[2:])
        return ((kind, lin, none, np.zeros(filters.TILT_STATE)), m.prm, ekf.z, P,
                np.ascontiguousarray(ekf.Q), np.zeros(ny), *book)
    fs = np.array(ekf.fs)
    est = (EST_TILT, (none, none, np.zeros((1, 1))), np.array(ekf.params()), fs)
    return (est, _no_model_prm(), np.zeros(6), np.zeros((6, 6)), np.zeros((6, 6)), np.zeros(ny),
            *book)


def _model_kind(prm: Any, ek: int) -> int:
    """The EKF's model kind (its plant's, -1 for a linear model); -1 for other estimators."""
    return int(prm[1]) if ek == EST_EKF and prm[0] == ROBOT_MODEL else -1


def _no_model_prm() -> tuple[Any, ...]:
    from upright.estimate._ekf import linear_prm

    return linear_prm(np.zeros((6, 6)), np.zeros((6, 1)), np.zeros((1, 6)), np.zeros((1, 1)),
                      np.zeros(1))


def run_fused_stack(plant: Any, controller: Any, bounds: Any, N: int, delay: int,
                    u_rec: Any, xhat_rec: Any, ucmd_rec: Any, uheld_rec: Any, suite: Any,
                    ekf: Any, sensed: Any, ref: Any) -> tuple[int, str | None]:
    """The compiled full-stack loop: the same draws, steps and records as the Python loop
    (``plant`` is the started :class:`~upright.sim.plant.SimulatedPlant`; its generator has
    drawn the sensors' per-run errors)."""
    S, h = plant.S, plant.h
    normals = plant.rng.standard_normal((N, 6))  # what the per-tick sampler would draw, in order
    imu = np.array([suite.imu.height, plant.sampler.gravity, math.sqrt(h * S)])
    state = plant.sampler.state
    imu_state = suite.kernel_rows(state, h * S)
    encoder = suite.encoder_params
    ny = len(sensed.channels)
    (est, prm, z, Pz, Q, Rd, gate, rejections, repeats, previous, stuck_mask, innovation,
     counts) = _estimator_arrays(ekf, ny)
    nz = z.size
    diag = {"innovation": np.full((N, ny), np.nan), "nis": np.full(N, np.nan),
            "z": np.full((N, nz), np.nan), "P": np.full((N, nz, nz), np.nan)}
    flags = np.zeros(1, dtype=np.int64)
    # every array the kernel writes, sized from the numbers it loops over (checked, not trusted)
    for name, array, rows in (("xhat_rec", xhat_rec, (0, N)), ("ucmd_rec", ucmd_rec, (0, N)),
                              ("uheld_rec", uheld_rec, (0, N)), ("u_rec", u_rec, (1, N * S + 1)),
                              ("sensed.y", sensed.y, (N,)), ("sensed.x_true", sensed.x_true, (N,)),
                              ("normals", normals, (N,))):
        if array.shape[1 if array.ndim == 3 else 0] not in rows:
            raise ParameterError(name, array.shape, f"{rows} rows for {N} ticks")
    if xhat_rec.shape[1] != ucmd_rec.shape[1] or xhat_rec.shape[1] != uheld_rec.shape[1]:
        raise ParameterError("records", (xhat_rec.shape, ucmd_rec.shape, uheld_rec.shape),
                             "the tick records kept alike")
    wk, wp, ws, ev, nev, law = wrapper_arrays(controller, plant.battery_voltage(), N)
    ck, cp, cs = controller_arrays(law, 1)
    ctl = (ck, cp, cs[0], cs[0].copy(), wk, wp, ws, ev, nev)
    kernel = _stack_kernel(plant.pk, plant.dk, est[0], _model_kind(prm, est[0]), wk, ck)
    k_done = kernel(plant.q, plant.P[0], plant.X[0], ctl, est,
                       float(bounds.lower[0]), float(bounds.upper[0]), N, S, plant.dt,
                       plant.floor, delay, plant.dist, plant.rec, u_rec, xhat_rec, ucmd_rec,
                       uheld_rec, imu, imu_state, normals, encoder, sensed.y, sensed.x_true,
                       sensed.bias_true, prm, z, Pz, Q, Rd, gate, rejections, repeats,
                       previous, stuck_mask, innovation, counts, diag["nis"], diag["z"],
                       diag["P"], diag["innovation"], plant.status, plant.event, flags, ref)
    state.bias[:] = imu_state[1]  # the biases walked over the run
    state.noise[:] = imu_state[14:16]  # and the filter's noise moved on
    keep_wrapper_state(controller, plant.battery_voltage(), ws, ev, nev)
    if isinstance(ekf, ExtendedKalmanFilter):
        sensed.diagnostics.update(diag)
    if est[0] == EST_TILT:
        ekf.fs = [float(v) for v in est[3]]
    reason = None
    if flags[0]:
        reason = (f"the estimator produced a non-finite estimate at t = {k_done * h * S:.6g} "
                  "s; it was not passed to the controller, and the run stopped there")
    return int(k_done), reason


@functools.cache
def _stack_kernel(pk: int, dk: int, ek: int, mk: int, wk: int, ck: int) -> Any:
    """:func:`stack_run` compiled for one robot's blocks, on first use: plant kind pk, drive
    law dk, estimator kind ek (the EKF's model kind mk: its plant's, or -1 for a linear model),
    wrapper flags wk and controller kind ck, all constants in its copy, so numba compiles only
    the branches that robot runs; its physics the plant's own compiled substeps, which the
    EKF's model shares. (Every estimator, controller and wrapper in one kernel was 28 s of a
    cold ``upright demo``.)"""
    tick, believed = _tick_kernels(wk, ck)
    calls: dict[str, Any] = {"control_tick": tick, "believed_input": believed}
    if ek == EST_EKF:
        calls["ekf_step"] = kernels(mk).step
    copy = specialised(stack_run, _stack_name(pk, dk, ek, mk, wk, ck), PK=pk, DK=dk, EK=ek,
                       physics=PHYSICS[pk, dk], **calls)
    return made(numba.njit(cache=True, nogil=True)(copy))


def _stack_name(pk: int, dk: int, ek: int, mk: int, wk: int, ck: int) -> str:
    ests = {EST_EKF: "ekf", EST_KF: "kf", EST_STEADY: "steady", EST_TILT: "tilt"}
    return (f"stack_run_{KIND_NAMES[pk]}_{DRIVE_NAMES[dk]}_{ests[ek]}"
            f"{'' if mk < 0 else mk}_w{wk}_c{ck}")


def stack_cached(robot: Any, controller: Any, actuator: Any) -> bool:
    """Whether the full-stack kernel of this robot, controller and actuator under the EKF
    (of the robot's own model) is on disk, compiled; told without compiling anything (no
    actuator: the ideal one, as a run takes it)."""
    from upright.actuate.saturation import Ideal

    actuator = Ideal() if actuator is None else actuator
    pk, dk = int(robot.kernel_kind), int(actuator.drive_law().kind)
    wk, *_, law = wrapper_arrays(controller, None, 1)
    ck = controller_arrays(law, 1)[0]
    probe = numba.njit(cache=True)(specialised(  # the kernel's name, line and file: its index
        stack_run, _stack_name(pk, dk, EST_EKF, pk, wk, ck)))
    return cached(probe)
