"""The compiled engine: the tick of :mod:`upright.sim.tick` as compiled loops, for the blocks
it covers (:func:`compiled_why_not` says which it does not).

- :func:`upright.sim._feedback.run_feedback` (its own module): B robots on the true state
  under a controller (state feedback, PID, cascade) through a static limit, in the kernel for
  their plant's and drive law's kinds, with this module's control tick;
- :func:`stack_run`: one robot, IMU + encoder → EKF → controller → limit → RK4.

The same steps in the same order with the same pieces as the reference tick: the sampler of
:mod:`upright.sense._kernels`, the EKF step of :mod:`upright.estimate._ekf`, the physics of
:mod:`upright.plants.integrate`, the PID's and the cascade's own float arithmetic
(:func:`~upright.control.controllers.pid_update`, compiled here). Its noise is the run
generator's, drawn in the same order (biases and scales, then six normals a tick). Tests hold it
to the reference tick bit for bit.
"""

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
    CASCADE_LAW,
    NONFINITE,
    OK,
    PASS,
    PID_LAW,
    ROBOT_MODEL,
)
from upright._specialise import specialised
from upright.actuate import pwm, safety
from upright.actuate.motors import MotorDrive
from upright.actuate.saturation import Ideal, Saturation
from upright.control import controllers
from upright.control.controllers import PID, CascadePID, StateFeedback
from upright.errors import ParameterError
from upright.estimate import filters
from upright.estimate._ekf import ekf_step
from upright.estimate._ekf_kinds import kernels
from upright.estimate._kf import kf_step, steady_step
from upright.estimate.kalman import ExtendedKalmanFilter, KalmanFilter, SteadyStateKalman
from upright.interfaces import Kernel
from upright.plants.integrate import (
    DRIVE_NAMES,
    KIND_NAMES,
    PHYSICS,
    drive_input,
    generalised_forces,
    plant_accel,
)
from upright.sense._kernels import sample_imu_encoder

__all__ = [
    "compiled_why_not",
    "control_step",
    "controller_arrays",
    "made",
    "run_fused_stack",
    "stack_cached",
    "stack_run",
]


def _jit_with(function: Any, **calls: Any) -> Any:
    """``function`` compiled (cached on disk) with the plain functions it calls by these names
    replaced by their compiled versions: the same source serves Python and the engine."""
    return numba.njit(cache=True)(specialised(function, function.__qualname__, **calls))


_pid = numba.njit(cache=True)(controllers.pid_update)
_tilt = numba.njit(cache=True)(filters.tilt_update)
EST_EKF, EST_KF, EST_STEADY, EST_TILT = 0, 1, 2, 3
_cascade = _jit_with(controllers.cascade_update, pid_update=_pid)
NP, NS = controllers.PID_PARAMS, controllers.PID_STATE


# The controller kind (CK) and the wrappers (SAFE, MAPPED: 1 with, 0 without) of the copies
# _tick_kernels makes for one controller: constants there, so numba compiles only the branches
# that controller runs; -1 here, where the arguments choose at run time (the batch kernels).
CK, SAFE, MAPPED = -1, -1, -1


@numba.njit(cache=True)
def control_step(ck: int, cp: Any, cs: Any, x: Any, r: Any, dt: float, lo: float,
                 hi: float) -> float:
    """u_k of controller kind ``ck`` (parameters cp, this robot's run state cs) at x̂ = x and
    reference r (empty: the controller's own): u = offset − Σ x_n K_n (in StateFeedback's
    order; offset = u_eq + Σ r_n K_n with a reference), or the PID's or the cascade's own
    :func:`~upright.control.controllers.pid_update` arithmetic."""
    has_r = r.shape[0] > 0
    if CK == PID_LAW or (CK < 0 and ck == PID_LAW):
        setpoint = r[int(cp[4])] if has_r else cp[3]
        u: float = _pid(cp, cs, x[int(cp[4])], x[int(cp[5])], setpoint, dt, lo, hi)
        return u
    if CK == CASCADE_LAW or (CK < 0 and ck == CASCADE_LAW):
        r_outer = r[int(cp[NP + 4])] if has_r else cp[NP + 3]
        r_inner = r[int(cp[4])] if has_r else cp[3]
        v: float = _cascade(cp[:NP], cs[:NS], cp[NP:2 * NP], cs[NS:2 * NS], cs[2 * NS:], x,
                            r_outer, r_inner, dt, lo, hi, cp[2 * NP], int(cp[2 * NP + 1]))
        return v
    offset = cp[0]
    if has_r:  # StateFeedback.offset_at's order
        acc_r = r[0] * cp[1]
        for n in range(1, 4):
            acc_r += r[n] * cp[1 + n]
        offset = cp[5] + acc_r
    acc = 0.0
    for n in range(4):
        acc += x[n] * cp[1 + n]
    w: float = offset - acc
    return w


NSP, NSS = 5, safety.SAFETY_STATE  # the safety layer's parameters and state
NMP = 11  # the PWM mapper's parameters (pwm_duty's mp); its state: [speed, saturated]
SAFETY_ON, MAPPER_ON = 1, 2  # wrapper flags
_duty = numba.njit(cache=True)(pwm.pwm_duty)
_range = numba.njit(cache=True)(pwm.command_range)
_believed = numba.njit(cache=True)(pwm.believed_command)
_trip = numba.njit(cache=True)(safety.safety_trip)
_gate = _jit_with(safety.safety_gate, safety_trip=_trip)


@numba.njit(cache=True)
def _mapped(wk: int, wp: Any, ws: Any, ck: int, cp: Any, cs: Any, x: Any, r: Any,
            dt: float, lo: float, hi: float) -> float:
    """The law's command, through the PWM mapper when there is one (the range of commands it
    does not clip at the wheels' speed given to the law as its bounds, the command turned into
    a duty)."""
    if MAPPED == 1 or (MAPPED < 0 and wk & MAPPER_ON):
        mp = wp[NSP:]
        speed = x[1] / mp[9] + x[3]
        low, high = _range(mp, speed)
        torque = control_step(ck, cp, cs, x, r, dt, low, high)
        ws[NSS] = speed
        if not math.isfinite(torque):
            return math.nan
        ws[NSS + 1] = 0.0 if (low <= torque and torque <= high) else 1.0
        d: float = _duty(mp, torque, speed)
        return d
    return control_step(ck, cp, cs, x, r, dt, lo, hi)


@numba.njit(cache=True)
def control_tick(wk: int, wp: Any, ws: Any, cs0: Any, ev: Any, nev: Any, ck: int, cp: Any,
                 cs: Any, x: Any, r: Any, dt: float, lo: float, hi: float) -> float:
    """u_k of the controller as it runs on the robot: the safety layer's gate
    (:func:`~upright.actuate.safety.safety_gate`; its trips and re-arms recorded in ev as
    [code, time, tilt, time over, battery]), the mapper, the law; the law's state back to cs0
    while the motors are held off."""
    if SAFE == 0 or (SAFE < 0 and not wk & SAFETY_ON):
        return _mapped(wk, wp, ws, ck, cp, cs, x, r, dt, lo, hi)
    ss = ws[:NSS]
    gate = _gate(wp[:NSP], ss, abs(x[2]), dt)
    if gate == safety.RUN:
        u = _mapped(wk, wp, ws, ck, cp, cs, x, r, dt, lo, hi)
        if math.isfinite(u):
            return u
        gate = _trip(ss, safety.TRIP_NONFINITE)
    for n in range(cs.shape[0]):  # the inner controllers reset: no windup while off
        cs[n] = cs0[n]
    ws[NSS] = 0.0
    ws[NSS + 1] = 0.0
    if gate != safety.HOLD:
        e = nev[0]
        ev[e, 0], ev[e, 1], ev[e, 2], ev[e, 3], ev[e, 4] = gate, ss[5], ss[6], ss[7], ss[4]
        nev[0] = e + 1
    return 0.0


@numba.njit(cache=True)
def believed_input(wk: int, wp: Any, ws: Any, u: float, lo: float, hi: float) -> float:
    """What the estimator is told the held command u gives (the reference tick's ``told``)."""
    if (SAFE == 1 or (SAFE < 0 and wk & SAFETY_ON)) and ws[3] != 0.0:
        return 0.0
    if MAPPED == 1 or (MAPPED < 0 and wk & MAPPER_ON):
        t: float = _believed(wp[NSP:], u, ws[NSS])
        return t
    if SAFE == 1 or (SAFE < 0 and wk & SAFETY_ON):
        return u
    return min(max(u, lo), hi)


@functools.cache
def _tick_kernels(wk: int, ck: int) -> tuple[Any, Any]:
    """(control_tick, believed_input) compiled for the wrapper flags wk and the controller kind
    ck alone (-1, -1: any, chosen at run time)."""
    if wk < 0:
        return control_tick, believed_input
    safe, mapped = int(bool(wk & SAFETY_ON)), int(bool(wk & MAPPER_ON))
    name = f"w{wk}_c{ck}"

    def copy(function: Any, suffix: str, **globals_: Any) -> Any:
        return made(numba.njit(cache=True)(specialised(
            function.py_func, f"{function.py_func.__name__}_{suffix}", **globals_)))

    step = copy(control_step, f"c{ck}", CK=ck)
    mapped_ = copy(_mapped, name, MAPPED=mapped, control_step=step)
    tick = copy(control_tick, name, SAFE=safe, _mapped=mapped_)
    return tick, copy(believed_input, f"w{wk}", SAFE=safe, MAPPED=mapped)


def wrapper_arrays(controller: Any, voltage: float | None, N: int) -> tuple[Any, ...]:
    """(wk, wp, ws, ev, nev, law) of a controller under a safety layer and/or a PWM mapper:
    their parameters and start states, at the battery reading the run's ticks give them."""
    wk, wp, ws = 0, np.zeros(NSP + NMP), np.zeros(NSS + 2)
    law = controller
    if isinstance(law, safety.Safety):
        wk |= SAFETY_ON
        wp[:NSP] = law.params()
        ws[:NSS] = safety.initial_safety_state()
        if voltage is not None:
            ws[4] = voltage
        law = law.inner
    if isinstance(law, pwm.PwmMapper):
        wk |= MAPPER_ON
        wp[NSP:] = law.params()
        if voltage is not None:
            wp[NSP + 7] = voltage
        law = law.inner
    return wk, wp, ws, np.zeros((N, 5)), np.zeros(1, dtype=np.int64), law


def keep_wrapper_state(controller: Any, voltage: float | None, ws: Any, ev: Any,
                       nev: Any) -> None:
    """A compiled run's end as the wrappers' own state: the safety layer's trips and re-arms
    as its events, the PWM mapper's last battery reading, speed and saturation."""
    law = controller
    if isinstance(law, safety.Safety):
        law.events = []
        for code, t, tilt, over, volts in ev[:int(nev[0])]:
            record = [0.0, 0.0, 0.0, 0.0, volts, t, tilt, over]
            law.events.append(safety.safety_event(law, int(code), record))
        law.restore(ws[:NSS])
        law = law.inner
    if isinstance(law, pwm.PwmMapper):
        if voltage is not None:
            law.measure(voltage)
        law.restore(ws[NSS], bool(ws[NSS + 1]))


def controller_arrays(controller: Kernel, B: int) -> tuple[int, Any, Any]:
    """(kind, cp, cs (B, …)) of a law the compiled engine covers, in its reset state: what
    its kernel interface hands over (:class:`~upright.interfaces.Kernel`)."""
    return (int(controller.kind), np.asarray(controller.params(), dtype=np.float64),
            np.tile(np.asarray(controller.initial_state(), dtype=np.float64), (B, 1)))


# Each compiled copy of the full-stack kernel has its own plant kind, drive law, estimator and
# physics (_stack_kernel); these are the names the template uses.
PK, DK, EK = CARTPOLE, PASS, EST_EKF
physics: Any = None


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
    F = 0.0
    believed = 0.0
    x_hat = np.zeros(4)
    y = np.empty(y_rec.shape[1])
    no_r = np.zeros(0)
    robot = np.int64(0)  # robot 0, typed as every kernel passes it (a literal 0 compiles anew)
    for k in range(N):
        # sense: the state and its derivative under the force of the last period
        t = k * dt
        qx, tau, qh = generalised_forces(dist, 0, t)
        u_in = drive_input(DK, q, F, X[1], X[2], X[3])
        xdd, thdd = plant_accel(PK, P, X[1], X[2], X[3], u_in, qx, tau - qh * math.cos(X[2]))
        sample_imu_encoder(X, xdd, thdd, g, height, scale, bias, walk, dlpf, full_scale, lsb,
                           normals[k], root_dt, encoder, y, noise)
        for n in range(y.shape[0]):
            y_rec[k, n] = y[n]
        for n in range(4):
            xtrue_rec[k, n] = X[n]
        bias_rec[k] = bias[2]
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
            nis_rec[k] = nis
            for n in range(z.shape[0]):
                z_rec[k, n] = z[n]
                for c in range(z.shape[0]):
                    P_rec[k, n, c] = Pz[n, c]
            for n in range(innovation.shape[0]):
                innov_rec[k, n] = innovation[n]
        if not (math.isfinite(x_hat[0]) and math.isfinite(x_hat[1])
                and math.isfinite(x_hat[2]) and math.isfinite(x_hat[3])):
            status[0] = NONFINITE
            event[0] = -1 - k
            flags[0] = 1
            return k
        # control, hold, limit
        r = ref[k] if ref.shape[0] > 0 else no_r
        u = control_tick(wk, wp, ws, cs0, ev, nev, ck, cp, cs, x_hat, r, dt, lo, hi)
        if not math.isfinite(u):
            status[0] = NONFINITE
            event[0] = -1 - k
            return k
        queue[k % (delay + 1)] = u
        held = queue[(k + 1) % (delay + 1)] if k >= delay else 0.0
        F = min(max(held, lo), hi)
        believed = believed_input(wk, wp, ws, held, lo, hi)
        if xhat_rec.shape[1] > 0:  # the tick record (record="none" keeps none: (1, 0, 4))
            for n in range(4):
                xhat_rec[0, k, n] = x_hat[n]
            ucmd_rec[0, k, 0] = u
            uheld_rec[0, k, 0] = F
        if u_rec.shape[1] > 1:  # the substep record
            for j in range(k * S, (k + 1) * S):
                u_rec[0, j, 0] = F
        # the plant
        code, gstop = physics(P, X, F, k * S, (k + 1) * S, h, floor, robot, dist, rec, q)
        if code != OK:
            status[0] = code
            event[0] = gstop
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
    walk, _, full_scale, lsb = suite.imu_params
    imu_state = np.concatenate([np.stack([state.scale, state.bias, walk]),
                                suite.noise_rows(h * S), np.stack([full_scale, lsb]),
                                state.noise])  # rows as the kernel reads them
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


MADE: dict[str, Any] = {}  # the kernels the factories below compiled, by name


def made(kernel: Any) -> Any:
    """``kernel``, kept in :data:`MADE` by its name."""
    MADE[kernel.py_func.__name__] = kernel
    return kernel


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
    (of the robot's own model) is on disk, compiled; told without compiling anything."""
    pk, dk = int(robot.kernel_kind), int(actuator.drive_law().kind)
    wk, *_, law = wrapper_arrays(controller, None, 1)
    ck = controller_arrays(law, 1)[0]
    probe = numba.njit(cache=True)(specialised(  # the kernel's name, line and file: its index
        stack_run, _stack_name(pk, dk, EST_EKF, pk, wk, ck)))
    return cached(probe)


def compiled_why_not(controller: Any, actuator: Any, sensors: Any, estimator: Any,
                     robots: int = 1, dt: float | None = None) -> str | None:
    """None when the compiled engine covers the run, else what it does not cover."""
    law = controller
    if type(law) is safety.Safety:
        law = law.inner
    if type(law) is pwm.PwmMapper:
        law = law.inner
    if law is not controller and robots != 1:
        return "the safety layer and the PWM mapper run one robot"
    if type(law) not in (StateFeedback, PID, CascadePID):
        return (f"the controller is a {type(law).__name__}, not StateFeedback, PID or "
                "CascadePID (under a safety layer and a PWM mapper, if any)")
    if isinstance(law, StateFeedback) and law.dt is not None:
        return "the state feedback was designed for a sampling period (dlqr)"
    if isinstance(law, StateFeedback) and law.K.shape != (1, 4):
        return f"the gain has shape {law.K.shape}, not (1, 4)"
    if type(actuator) not in (Ideal, Saturation, MotorDrive):
        return (f"the actuator is a {type(actuator).__name__}, not Ideal, Saturation or "
                "MotorDrive")
    if sensors is None:
        return None
    shipped = (ExtendedKalmanFilter, KalmanFilter, SteadyStateKalman, filters.RawTilt,
               filters.ComplementaryFilter, filters.TiltKalman)
    if type(estimator) not in shipped:
        return (f"the estimator is a {type(estimator).__name__}, not the EKF, a Kalman filter "
                "or a tilt filter")
    if sensors.imu is None or sensors.full_state is not None:
        return "the sensors are not an IMU (+ encoder)"
    if sensors.dropouts or sensors.stuck or sensors.outliers:
        return "the sensors inject faults"
    # the estimator's channels are the sensors' (checked before: sim.tick.check_channels)
    if isinstance(estimator, KalmanFilter | SteadyStateKalman):
        m = estimator.model
        if dt is not None and abs(dt - m.dt) > 1e-12 * m.dt:
            return "the Kalman filter's model was discretised at another period"
    return None
